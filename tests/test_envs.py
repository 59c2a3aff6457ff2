import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import tangle_gym  # noqa: E402,F401
from baselines.scripted import RandomPolicy, ScriptedPicker  # noqa: E402
from tangle_gym.envs import TanglePickEnv  # noqa: E402

IDS = ["TanglePick-v0", "TangleBinPick-v0", "TanglePickQuota-v0"]
TINY = dict(n_targets_range=(5, 6), grain_count_range=(1, 10), preset="fast", pile_pool=2)


def _gl_available():
    try:
        import mujoco

        m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        mujoco.Renderer(m, 8, 8).close()
        return True
    except Exception:
        return False


GL = _gl_available()


def make(env_id, **kw):
    return gym.make(env_id, **{**TINY, **kw})


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = make(env_id, render_mode="rgb_array" if GL else None)
    check_env(env.unwrapped, skip_render_check=not GL)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = make(env_id)
    sb3_check(env.unwrapped, warn=True)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_determinism_same_seed_same_actions(env_id):
    out = []
    for _ in range(2):
        env = make(env_id)
        obs, info = env.reset(seed=7)
        a = env.unwrapped.encode_action(0.1, 4, 10)
        obs2, r, term, trunc, inf = env.step(a)
        out.append((obs, obs2, r, inf["picked"], inf["picked_mask"], inf["grains_lifted"]))
        env.close()
    (o1, p1, r1, k1, m1, g1), (o2, p2, r2, k2, m2, g2) = out
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(p1, p2)
    assert (r1, k1, g1) == (r2, k2, g2)
    np.testing.assert_array_equal(m1, m2)


def test_observations_do_not_share_memory_and_reset_randomises():
    env = make("TanglePick-v0", n_targets_range=(3, 9), pile_pool=4)
    obs = [env.reset(seed=s)[0] for s in range(6)]
    assert len({tuple(o) for o in obs}) > 1
    o1, _ = env.reset(seed=0)
    o2, _ = env.reset(seed=0)
    assert o1 is not o2 and not np.shares_memory(o1, o2)
    env.close()


def test_reward_equals_independently_recomputed_pick():
    env = make("TanglePick-v0", target_type="spiky")
    env.reset(seed=1)
    _, r, term, trunc, info = env.step(env.unwrapped.encode_action(0.1, 4, 10))
    res = env.unwrapped._last
    rim = env.unwrapped.world.cfg.container.height
    # recompute from the final state: every link centre above the rim + 5 mm
    import mujoco

    sc = env.unwrapped.world.scene(env.unwrapped._last_pile, env.unwrapped._last_params)
    d = mujoco.MjData(sc.model)
    d.qpos[:] = res.final_qpos
    mujoco.mj_kinematics(sc.model, d)
    lowest = d.xipos[sc.target_bodies][..., 2].min(axis=1)
    # the "clear" rule: those of them that touch nothing of the pile (on_pile: the rest)
    above = lowest > rim + 0.005
    assert r == float((above & ~res.on_pile).sum()) == info["picked"]
    np.testing.assert_array_equal(res.picked, above & ~res.on_pile)
    # targets frozen in the container are counted, and none of them is picked
    assert info["left_behind"] == int(res.left_behind.sum()) and not (res.left_behind & res.picked).any()
    # strands above the rim but still on the pile: reported, and never picked
    assert info["on_pile"] == res.n_on_pile == int(res.on_pile.sum()) and not (res.on_pile & ~above).any()
    assert term and not trunc
    env.close()


def test_bad_input_is_rejected_clearly():
    env = make("TanglePick-v0")
    with pytest.raises(gym.error.ResetNeeded):
        env.unwrapped.step(np.zeros(5, np.float32))
    env.reset(seed=0)
    for bad, msg in ((np.full(5, np.nan), "NaN"), (np.array([0, 0, np.inf, 0, 0]), "NaN or inf"),
                     (np.zeros(4), "shape"), (np.zeros((1, 5)), "shape"), ("fast", "numeric"),
                     (np.zeros(5, complex), "real")):
        with pytest.raises(ValueError, match=msg):
            env.unwrapped.step(bad)
    _, _, term, _, info = env.unwrapped.step(np.full(5, 3.0, np.float32))  # out of range: clipped
    assert term and info["action_clipped"]
    assert info["action"]["grain_count"] == 10 and info["action"]["grain_type"] == 4
    with pytest.raises(gym.error.ResetNeeded):
        env.unwrapped.step(np.zeros(5, np.float32))  # after termination
    with pytest.raises(ValueError):
        env.unwrapped.encode_action(0.5, 4, 10)  # drop height out of range
    with pytest.raises(ValueError):
        env.unwrapped.encode_action(0.1, 9, 10)  # unknown grain type
    for kw in (dict(target_type="curly"), dict(grain_material="gold"), dict(n_targets_range=(0, 5)),
               dict(grain_count_range=(1, 500)), dict(preset="turbo"), dict(max_grain_type=12),
               dict(render_mode="human"), dict(width=0), dict(height=481), dict(width=320.5),
               dict(camera="front")):
        with pytest.raises(ValueError):
            TanglePickEnv(**kw)
    env.close()


def test_decode_encode_round_trip():
    env = make("TanglePick-v0", grain_count_range=(1, 200))
    u = env.unwrapped
    a = u.encode_action(0.05, 3, 120, energise_delay=-0.1, dwell=0.2)
    d = u.decode_action(a)
    assert d["grain_type"] == 3 and d["grain_count"] == 120
    assert d["drop_height"] == pytest.approx(0.05, abs=1e-6) and d["energise_delay"] == pytest.approx(-0.1, abs=1e-6)
    assert d["dwell"] == pytest.approx(0.2, abs=1e-6)
    env.close()


def test_bin_pick_pile_persists_and_shrinks():
    env = make("TangleBinPick-v0", target_type="spiky", max_picks=3, n_targets_range=(6, 6))
    obs, _ = env.reset(seed=2)
    left = 6
    steps = 0
    while True:
        obs, r, term, trunc, info = env.step(env.unwrapped.encode_action(0.1, 4, 10))
        steps += 1
        assert info["targets_left"] == left - info["picked"]
        left = info["targets_left"]
        assert obs[2] == pytest.approx(left / 400)
        if term or trunc:
            break
    assert (term and left == 0) or (trunc and steps == 3)
    env.close()


def test_bin_pick_pile_health_carries_every_earlier_pick(monkeypatch):
    """The bin a later pick works on came out of the earlier picks: an unhealthy pick (here a
    diverged, stopped one) marks every later pick of the episode unhealthy, not only itself."""
    env = make("TangleBinPick-v0", target_type="spiky", max_picks=3, n_targets_range=(6, 6))
    env.reset(seed=2)
    world = env.unwrapped.world
    real = world.pick
    n0 = len(env.unwrapped._pile.health.phases)

    def diverging(pile, params, seed, observer=None):
        res = real(pile, params, seed, observer)
        res.health.phases[0].stopped = True
        return res

    monkeypatch.setattr(world, "pick", diverging)
    _, _, term, trunc, info = env.step(env.unwrapped.encode_action(0.1, 0, 2))  # bars: few targets leave
    assert not info["health_ok"] and not term and not trunc
    monkeypatch.setattr(world, "pick", real)
    _, _, _, _, info = env.step(env.unwrapped.encode_action(0.1, 0, 2))
    assert info["health"]["pick"]["ok"] and not info["health"]["pile"]["ok"] and not info["health_ok"]
    phases = info["health"]["pile"]["phases"]
    assert len(phases) > n0 and phases[n0]["stopped"]
    env.close()


def test_quota_reward_is_minus_miss():
    env = make("TanglePickQuota-v0", quota_range=(2, 4))
    obs, info = env.reset(seed=3)
    assert 2 <= info["quota"] <= 4 and obs[-1] == pytest.approx(info["quota"] / 400)
    _, r, *_, inf = env.step(env.unwrapped.encode_action(0.1, 4, 10))
    assert r == -abs(inf["picked"] - info["quota"]) and inf["miss"] == inf["picked"] - info["quota"]
    env.close()


def test_height_map_observation():
    env = make("TanglePick-v0", height_map_size=4)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4 + 16,) and obs[4:].max() > 0 and obs[4:].max() <= obs[3] + 1e-6
    env.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec(mode):
    envs = gym.make_vec("TanglePick-v0", num_envs=2, vectorization_mode=mode, **TINY)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 4)
    obs, r, term, trunc, info = envs.step(np.stack([ScriptedPicker(envs.envs[0] if mode == "sync" else
                                                                   gym.make("TanglePick-v0", **TINY)).predict(obs[0])[0]] * 2))
    assert r.shape == (2,) and term.all()
    envs.close()


@pytest.mark.skipif(not GL, reason="no OpenGL backend (MUJOCO_GL=egl/osmesa) on this machine")
@pytest.mark.parametrize("mode", ["rgb_array", "depth_array"])
def test_render_modes(mode):
    # from the top camera: the side camera's view ends below the lifted magnet, so its depth image
    # saw the pick only in a pixel or two of the pile (none since fast's 5 mm start, session 19),
    # and its colour image mostly in the magnet's shadow
    env = make("TanglePick-v0", render_mode=mode, width=64, height=48, camera="top")
    env.reset(seed=0)
    img0 = env.render()
    env.step(env.unwrapped.encode_action(0.1, 4, 10))
    img1 = env.render()
    assert img1.shape[:2] == (48, 64) and (img1.ndim == 3) == (mode == "rgb_array")
    changed = np.abs(img1.astype(float) - img0.astype(float)).reshape(48, 64, -1).max(axis=2) > 1e-4
    assert changed.sum() > 100, changed.sum()  # grains and magnet are now in the picture (381 depth pixels)
    env.unwrapped.record_next_pick(every=20)
    env.reset(seed=1)
    env.step(env.unwrapped.encode_action(0.1, 4, 10))
    assert len(env.unwrapped.last_frames) > 2
    env.close()


@pytest.mark.skipif(not GL, reason="no OpenGL backend (MUJOCO_GL=egl/osmesa) on this machine")
def test_save_video_of_a_pick(tmp_path):
    from PIL import Image

    from tangle_gym.envs import save_video

    env = make("TanglePick-v0", render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    env.unwrapped.record_next_pick(every=10)
    env.step(env.unwrapped.encode_action(0.1, 4, 10))
    frames = env.unwrapped.last_frames
    path = save_video(frames, tmp_path / "pick.gif", fps=10)
    with Image.open(path) as im:
        assert im.size == (64, 48) and im.n_frames == len(frames) > 2
    with pytest.raises(ValueError, match="no frames"):
        save_video([], tmp_path / "x.gif")
    with pytest.raises(ValueError, match=".gif"):
        save_video(frames, tmp_path / "x.mp4")
    with pytest.raises(ValueError, match="uint8"):
        save_video([f.astype(float) for f in frames], tmp_path / "x.gif")
    env.close()


@pytest.mark.slow
def test_scripted_picker_with_cornered_grains_beats_bars_on_same_seeds():
    """The paper's central contrast through the env and the evaluation: the fixed procedure with
    type-4 grains picks more than the same procedure with type-0 bars, on the same piles and seeds.
    (Against the random policy no claim is made: picks are bimodal, and 4 episodes cannot resolve
    it; 8 episodes at pick physics 0.3.0 gave 17.0 +- 11.6 against 8.4 +- 10.9, docs/rl.md.)
    Non-spiky targets: since `fast`'s stems carry reference's spikes (session 30) it lifts a 30-strand
    spiky pile as rarely as `reference` does (0, 8, 0 and 0 with type 4 here), which 4 episodes
    cannot tell from bars; a non-spiky pile comes up whole (29 of 30 in each, bars 0 or 1)."""
    kw = dict(n_targets_range=(30, 30), target_type="non-spiky", preset="fast", pile_pool=2)
    from baselines.evaluate import evaluate

    probe = gym.make("TanglePick-v0", **kw)
    s = evaluate("TanglePick-v0", ScriptedPicker(probe, grain_count=100), 4, seed=0, env_kwargs=kw)
    bars = evaluate("TanglePick-v0", ScriptedPicker(probe, grain_type=0, grain_count=100), 4, seed=0, env_kwargs=kw)
    for run in (s, bars):
        assert len(run["rows"]) == 4 and run["summary"]["healthy_episodes"] == 4, run["summary"]
        assert run["summary"]["picked"]["mean"] == pytest.approx(np.mean([r["picked"] for r in run["rows"]]))
    assert s["summary"]["picked"]["mean"] > bars["summary"]["picked"]["mean"] + 3, (s["rows"], bars["rows"])


def test_show_actions_prints_the_decoded_action_beside_what_the_reset_drew(capsys):
    """``evaluate --show-actions``: resets only, the quota env's quota beside each action."""
    from baselines.evaluate import main

    kw = '{"n_targets_range": [3, 3], "preset": "fast", "pile_pool": 1, "quota_range": [1, 3]}'
    out = main(["--env", "TanglePickQuota-v0", "--policies", "scripted", "--episodes", "0", "--show-actions", "3",
                "--env-kwargs", kw])
    rows = out["scripted"]
    assert [r["seed"] for r in rows] == [0, 1, 2]
    assert all(1 <= r["quota"] <= 3 and r["grain_type"] == 4 and r["n_targets"] == 3 for r in rows)
    text = capsys.readouterr().out
    assert "quota" in text and "grain_count" in text and len(text.strip().splitlines()) == 5
    with pytest.raises(SystemExit):
        main(["--episodes", "0"])


def test_random_policy_is_seeded_and_inside_the_action_space():
    probe = gym.make("TanglePick-v0", n_targets_range=(30, 30), preset="fast")
    a, b = RandomPolicy(probe, seed=3), RandomPolicy(probe, seed=3)
    obs = np.zeros(probe.observation_space.shape, np.float32)
    acts = [a.predict(obs)[0] for _ in range(5)]
    assert all(probe.action_space.contains(x) for x in acts)
    assert all(np.array_equal(x, b.predict(obs)[0]) for x in acts)
    assert not np.array_equal(acts[0], acts[1])
    assert a.predict(np.zeros((3,) + probe.observation_space.shape, np.float32))[0].shape == (3, 5)
