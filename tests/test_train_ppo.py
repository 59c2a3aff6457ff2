import csv
import json
import tempfile
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")


def test_train_smoke_save_load_and_evaluate(tmp_path):
    from baselines.evaluate import main as evaluate_main
    from baselines.train_ppo import Args, train

    kw = {"preset": "fast", "n_targets_range": [4, 4], "grain_count_range": [1, 8], "pile_pool": 1}
    args = Args(env_kwargs=kw, total_timesteps=8, n_steps=4, batch_size=4, eval_every=4,
                eval_episodes=1, out=str(tmp_path), n_envs=2, vec="subproc")
    stray = set(Path(tempfile.gettempdir()).glob("SB3-*"))
    model, summary = train(args)
    assert set(Path(tempfile.gettempdir()).glob("SB3-*")) == stray  # SB3's log goes to the run folder
    assert (tmp_path / "sb3_log" / "progress.csv").exists()
    assert (tmp_path / "model.zip").exists() and summary["timesteps"] >= 8
    hist = json.loads((tmp_path / "eval.json").read_text())
    assert {h["policy"] for h in hist} == {"scripted", "ppo"}
    assert [h["timesteps"] for h in hist if h["policy"] == "ppo"][0] == 0  # the untrained policy first
    assert (tmp_path / "learning_curve.png").stat().st_size > 1000
    res = evaluate_main(["--env", "TanglePick-v0", "--policies", str(tmp_path / "model.zip"), "scripted",
                         "--episodes", "1", "--env-kwargs", json.dumps(kw), "--out", str(tmp_path / "e.csv")])
    assert set(res) == {str(tmp_path / "model.zip"), "scripted"}
    assert (tmp_path / "e.csv").read_text().count("\n") == 3
    with (tmp_path / "e.csv").open() as f:  # each episode's strands left out of the count, on the pile
        assert all(int(r["on_pile"]) >= 0 for r in csv.DictReader(f))


def test_train_with_normalized_observations_evaluates_with_the_saved_statistics(tmp_path):
    import gymnasium as gym
    import numpy as np

    from baselines.evaluate import ObsNormalizedPolicy, load_policy
    from baselines.train_ppo import Args, train

    kw = {"preset": "fast", "n_targets_range": [4, 4], "grain_count_range": [1, 8], "pile_pool": 1,
          "quota_range": [1, 3]}
    args = Args(env_id="TanglePickQuota-v0", env_kwargs=kw, total_timesteps=8, n_envs=1, n_steps=4, batch_size=4,
                eval_every=0, out=str(tmp_path), vec="dummy", normalize_obs=True, tensorboard=True,
                progress_bar=True)
    model, _ = train(args)
    assert (tmp_path / "obs_norm.npz").exists()
    log = tmp_path / "sb3_log"  # SB3's log in the run folder, TensorBoard events beside it when asked
    assert list(log.glob("events.out.tfevents.*"))
    assert "train/approx_kl" in (log / "progress.csv").read_text().splitlines()[0]
    env = gym.make("TanglePickQuota-v0", **kw)
    pol = load_policy(str(tmp_path / "model.zip"), env.unwrapped)
    assert isinstance(pol, ObsNormalizedPolicy)
    obs, _ = env.reset(seed=0)
    z = (obs - pol.mean) / np.sqrt(pol.var + pol.epsilon)
    assert np.allclose(pol.normalize(obs), np.clip(z, -pol.clip, pol.clip), atol=1e-6)
    assert np.array_equal(pol.predict(obs)[0], model.predict(pol.normalize(obs), deterministic=True)[0])
    assert not np.allclose(pol.var, 1.0)  # statistics were gathered in training, not the initial ones
    env.close()
