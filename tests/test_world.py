import dataclasses
import re

import mujoco
import numpy as np
import pytest

from tangle_gym.geometry import ACRYLIC, STEEL, GrainSpec
from tangle_gym.world import (PRESETS, HealthMonitor, PickParams, World, build_scene, default_config, magnet_force,
                              make_pile, picked_targets)
from tangle_gym.world.hard_cases import HARD_CASES, run_hard_case
from tangle_gym.world.health import HealthReport, PhaseHealth
from tangle_gym.world.scene import GRAIN, MAGNET, STATIC, TARGET, new_spec
from tangle_gym.world.protocol import _SAMPLE_EVERY, _grain_tops, _run, pick

CFG = default_config("fast")


def collide(g1, g2, m):
    return bool((m.geom_contype[g1] & m.geom_conaffinity[g2]) or (m.geom_contype[g2] & m.geom_conaffinity[g1]))


def test_presets_and_bad_config():
    for p in ("fast", "default", "reference"):
        assert default_config(p).preset == p
    with pytest.raises(ValueError):
        default_config("turbo")
    with pytest.raises(ValueError):
        dataclasses.replace(CFG.solver, timestep=0.01)
    with pytest.raises(ValueError):
        dataclasses.replace(CFG.magnet, strength=-1)
    with pytest.raises(ValueError):
        dataclasses.replace(CFG.targets, n_links=1)
    with pytest.raises(ValueError, match="curl_time"):
        dataclasses.replace(CFG.protocol, curl_time=CFG.protocol.pour_time + 0.1)
    for bad in (dict(drop_still_speed=0.0), dict(drop_still_speed=np.nan), dict(drop_gap=-0.001)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            dataclasses.replace(CFG.protocol, **bad)
    # the cache key changes with any physical constant
    assert CFG.key("x") != CFG.replace(magnet=dataclasses.replace(CFG.magnet, strength=9.0)).key("x")


def test_model_bodies_masses_and_filters():
    specs = [GrainSpec(4), GrainSpec(0), GrainSpec(2, material=ACRYLIC)]
    sc = build_scene(CFG, specs, n_targets=3, target_type="spiky", magnet=True)
    m = sc.model
    assert sc.n_grains == 3 and sc.target_bodies.shape == (3, CFG.targets.n_links)
    # one geom per segment, one body per grain
    assert [int(m.body_geomnum[b]) for b in sc.grain_body] == [5, 1, 3]
    # masses: capsules of the spec's material (caps included), type 4 ~ 5x type 0
    r, L = 0.00075, 0.01
    capsule = np.pi * r**2 * L + 4 / 3 * np.pi * r**3
    assert m.body_mass[sc.grain_body[1]] == pytest.approx(capsule * STEEL.density, rel=1e-6)
    assert m.body_mass[sc.grain_body[0]] == pytest.approx(5 * capsule * STEEL.density, rel=1e-6)
    assert m.body_mass[sc.grain_body[2]] == pytest.approx(3 * capsule * ACRYLIC.density, rel=1e-6)
    assert list(sc.ferromagnetic) == [True, True, False]
    # qpos layout: targets first
    assert sc.grain_qadr.min() == sc.n_target_qpos
    # contact filters
    gg = sc.grain_geoms[0]
    tg = sc.target_geoms[0]
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    stave = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "stave0")
    assert m.geom_contype[gg] == GRAIN and m.geom_contype[tg] == TARGET
    assert m.geom_contype[sc.magnet_geom] == MAGNET and m.geom_contype[floor] == STATIC
    assert collide(gg, sc.grain_geoms[-1], m) and collide(gg, tg, m) and collide(gg, sc.magnet_geom, m)
    assert collide(tg, stave, m) and collide(gg, floor, m)
    assert not collide(sc.magnet_geom, stave, m) and not collide(floor, stave, m)
    # target joints are springy, as EI / l
    j = m.body_jntadr[sc.target_bodies[0, 1]]
    assert m.jnt_stiffness[j] == pytest.approx(CFG.targets.spiky_bending_stiffness / CFG.targets.link_length)
    with pytest.raises(ValueError):
        build_scene(CFG, [], 2, target_type="curly")


def _grain_scene(specs):
    sc = build_scene(CFG, specs, magnet=True)
    d = mujoco.MjData(sc.model)
    for i, a in enumerate(sc.grain_qadr):
        d.qpos[a:a + 3] = [0.01 * i, 0, 0.01]
        d.qpos[a + 3] = 1
    mujoco.mj_forward(sc.model, d)
    return sc, d


def test_magnet_pulls_only_ferromagnetic_grains_below_its_face():
    sc, d = _grain_scene([GrainSpec(1), GrainSpec(1, material=ACRYLIC), GrainSpec(1)])
    f = magnet_force(sc, d, strength=8.0, face_z=0.015, axis_xy=(0, 0))
    w = sc.model.body_mass[sc.grain_body[0]] * 9.81
    assert f[0] > 0 and f[2] > 0 and f[1] == 0
    assert f[0] == pytest.approx(8 * w * np.exp(-(0.015 - d.xipos[sc.grain_body[0], 2]) / CFG.magnet.range))
    assert magnet_force(sc, d, strength=0.0, face_z=0.015, axis_xy=(0, 0)).max() == 0
    # grains above the face are not pulled; force decays with distance
    assert magnet_force(sc, d, 8.0, face_z=0.0, axis_xy=(0, 0)).max() == 0
    assert magnet_force(sc, d, 8.0, 0.05, (0, 0))[0] < f[0]


def test_pick_rule_on_constructed_states():
    rim = 0.06
    links = np.zeros((3, 4, 3))
    links[0, :, 2] = 0.10              # fully lifted
    links[1, :, 2] = [0.10, 0.09, 0.08, 0.062]  # one link still at the rim
    links[2, :, 2] = 0.01              # in the pile
    assert picked_targets(links, rim).tolist() == [True, False, False]
    assert picked_targets(links, rim, clearance=0.0).tolist() == [True, True, False]
    with pytest.raises(ValueError):
        picked_targets(np.zeros((3, 4)), rim)


@pytest.mark.parametrize("cross_section", ["round", "beads"])
def test_grain_at_rest_stays(cross_section):
    sc = build_scene(CFG, [GrainSpec(4, cross_section=cross_section)])
    d = mujoco.MjData(sc.model)
    a = sc.grain_qadr[0]
    d.qpos[a:a + 3] = [0, 0, 0.00075]
    d.qpos[a + 3] = 1
    mon = HealthMonitor(sc)
    mon.begin(d, "rest")
    mujoco.mj_step(sc.model, d, nstep=500)
    h = mon.end(d)
    assert np.linalg.norm(d.qpos[a:a + 3] - [0, 0, 0.00075]) < 3e-4
    assert not h.warnings and not h.nan and np.abs(d.qvel).max() < 1e-2


def test_grains_with_torsional_or_rolling_friction_get_condim_6_and_nothing_else_does():
    """Only a material with torsional or rolling friction makes condim-6 contacts, with its own
    coefficients: every other geom leaves those components at 0, so that a pair (which takes the
    larger of each) has the grain's."""
    from tangle_gym.geometry import ACRYLIC

    rolling = dataclasses.replace(ACRYLIC, name="rolling acrylic", rolling_friction=1e-4)
    sc = build_scene(CFG, [GrainSpec(2, material=rolling), GrainSpec(2, material="acrylic")], n_targets=1,
                     target_type="spiky", magnet=True)
    m = sc.model
    g0, g1 = (np.flatnonzero(m.geom_bodyid == b) for b in sc.grain_body)
    assert set(m.geom_condim[g0].tolist()) == {6} and np.allclose(m.geom_friction[g0], [0.5, 0.0, 1e-4])
    others = np.setdiff1d(np.arange(m.ngeom), g0)
    assert set(m.geom_condim[others].tolist()) == {3} and not m.geom_friction[others, 1:].any()
    assert len(g1) and not m.geom_friction[g1, 1:].any()
    with pytest.raises(ValueError, match="rolling_friction"):
        dataclasses.replace(ACRYLIC, rolling_friction=-1.0)


def test_bead_grains_are_sphere_chains_of_the_round_grains_mass():
    """``cross_section="beads"``: spheres of the thickness along the centre line, at most one
    radius apart, through every vertex, weighing what the spec says (the overlaps discounted)."""
    from tangle_gym.world.scene import bead_centres

    gs = GrainSpec(3, cross_section="beads", material="acrylic")
    sc = build_scene(CFG, [gs, GrainSpec(3, material="acrylic")])
    m, b = sc.model, sc.grain_body[0]
    geoms = np.flatnonzero(m.geom_bodyid == b)
    assert set(m.geom_type[geoms].tolist()) == {int(mujoco.mjtGeom.mjGEOM_SPHERE)}
    assert np.allclose(m.geom_size[geoms, 0], gs.thickness / 2)
    assert m.body_mass[b] == pytest.approx(gs.mass, rel=1e-9)
    v = sc.grain_local_vertices[0]
    c = bead_centres(v, gs.thickness / 2)
    assert len(geoms) == len(c) == 1 + 4 * int(np.ceil(gs.segment_length / (gs.thickness / 2)))
    assert np.linalg.norm(np.diff(c, axis=0), axis=1).max() <= gs.thickness / 2 + 1e-12
    assert all(np.isclose(np.linalg.norm(c - p, axis=1), 0).any() for p in v)
    with pytest.raises(ValueError, match="cross_section"):
        GrainSpec(3, cross_section="bumpy")
    # ten bead grains lying on the hourglass's upper floor make a contact per sphere and more (over
    # 1,000): the arena holds them (MuJoCo's default one overflowed in the pour, mjWARN_CNSTRFULL,
    # before build_scene sized it)
    from tangle_gym.world.granular import hourglass_escape

    g4 = GrainSpec(4, cross_section="beads", material="acrylic")
    r = hourglass_escape(CFG, [g4] * 10, 5 * g4.diameter, 2 * g4.diameter, seed=0, vibrate_time=0.05)
    assert r.health.ok, r.health.problems


def test_a_batched_pour_drops_no_grain_from_high_up_and_lands_them_all():
    """``pour_batch_drop``: a column that reaches about 0.5 m in a narrow container (50 type-1
    grains, 50 mm) is poured a few layers at a time: no grain falls much more than the batch
    drop (all at once the top grains land at 3 m/s), every grain ends in the container, the
    phases are healthy and the grains' collisions are all back on."""
    import dataclasses as dc

    from tangle_gym.world.granular import pour_and_vibrate

    g = GrainSpec(1, material="acrylic")
    fast = {}
    for bd in (None, 0.05):
        r = pour_and_vibrate(CFG, [g] * 50, 0.05, 0.1, seed=0, vibrate_time=0.0, settle_time=0.0, pour_batch_drop=bd)
        assert r.health.ok, r.health.problems
        assert (r.com_z < 0.1).all() and (r.com_z > 0).all()
        pours = [p for p in r.health.phases if p.phase == "pour"]
        fast[bd] = max(p.max_speed for p in pours)
        assert len(pours) == 1 if bd is None else len(pours) >= 3
    assert fast[None] > 2.5 and fast[0.05] < np.sqrt(2 * 9.81 * (0.05 + g.diameter)) + 0.3, fast
    from tangle_gym.world.granular import _pour

    sc = build_scene(CFG.replace(container=dc.replace(CFG.container, diameter=0.05, height=0.1)), [g] * 50)
    contype, conaffinity = sc.model.geom_contype.copy(), sc.model.geom_conaffinity.copy()
    data, _, rep, _ = _pour(sc, 0, 0.0, batch_drop=0.05)
    assert len(rep.phases) >= 3  # it did pour in batches, holding the rest without collisions
    np.testing.assert_array_equal(sc.model.geom_contype, contype)
    np.testing.assert_array_equal(sc.model.geom_conaffinity, conaffinity)
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="pour_batch_drop"):
            pour_and_vibrate(CFG, [g] * 2, 0.05, 0.1, seed=0, vibrate_time=0.0, pour_batch_drop=bad)
        with pytest.raises(ValueError, match="pour_tilt_deg"):
            pour_and_vibrate(CFG, [g] * 2, 0.05, 0.1, seed=0, vibrate_time=0.0, pour_tilt_deg=bad - 1)


def test_poured_grains_tilt_as_asked_and_do_not_overlap():
    """``_place_grains(tilt_max_deg=...)``: up to 35 degrees by default (grain planes within
    49 degrees of the horizontal), uniformly random orientations at 90; never overlapping."""
    from scipy.spatial.transform import Rotation

    from tangle_gym.world.protocol import _place_grains

    sc = build_scene(CFG, [GrainSpec(4)] * 60)
    for tilt, steep in ((35.0, False), (90.0, True)):
        pos, quat = _place_grains(sc, np.random.default_rng(0), 0.01, tilt_max_deg=tilt)
        nz = np.abs(Rotation.from_quat(quat, scalar_first=True).apply([0, 0, 1])[:, 2])  # plane normal
        assert (nz < 0.5).any() == steep and nz.min() > (0.0 if steep else np.cos(np.deg2rad(50)))
        d = mujoco.MjData(sc.model)
        for i in range(len(pos)):
            d.qpos[sc.grain_qadr[i]:sc.grain_qadr[i] + 7] = [*pos[i], *quat[i]]
        mujoco.mj_forward(sc.model, d)
        assert d.ncon == 0  # nothing touches: not each other, not the container, not the floor


@pytest.mark.parametrize("target_type", ["non-spiky", "spiky"])
def test_strand_rooted_at_middle_or_base_is_the_same_mechanics(target_type):
    """Rooting the chain at its middle link (the speed-up) changes the coordinates, not the system:
    the same placed strand has the same geometry, the same spring torques and, falling freely while
    it springs towards its rest curl, the same motion (to integration error: compared at 10 us)."""
    from tangle_gym.world.protocol import _target_link_pos, place_targets

    out = []
    for root in ("middle", "base"):
        cfg = CFG.replace(targets=dataclasses.replace(CFG.targets, root=root))
        sc = build_scene(cfg, [], 1, target_type)
        m = sc.model
        m.opt.timestep = 1e-5
        d = mujoco.MjData(m)
        d.qpos[: sc.n_target_qpos] = place_targets(sc, np.random.default_rng(7), z0=0.2)  # in the air
        mujoco.mj_forward(m, d)
        # geoms and joint spring torques in link order (the bodies' order differs between layouts)
        tb = sc.target_bodies[0]
        g = np.concatenate([np.flatnonzero(m.geom_bodyid == b) for b in tb])
        ball = [b for b in tb if m.jnt_type[m.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_BALL]
        torque = sorted(np.linalg.norm(d.qfrc_spring[m.jnt_dofadr[m.body_jntadr[b]] + np.arange(3)]) for b in ball)
        first = (d.geom_xpos[g].copy(), d.geom_xmat[g].copy(), np.array(torque))
        mass = m.body_mass[tb]
        com0 = mass @ d.xipos[tb] / mass.sum()
        for _ in range(20):  # 20 ms of falling and springing towards the rest curl, no contact
            mujoco.mj_step(m, d, nstep=100)
            assert d.ncon == 0
        mujoco.mj_kinematics(m, d)
        com = mass @ d.xipos[tb] / mass.sum()
        # internal forces do not move the centre of mass: free fall
        np.testing.assert_allclose(com0 - com, [0, 0, 0.5 * 9.81 * 0.02 ** 2], atol=5e-5)
        out.append((first, _target_link_pos(sc, d), sc.target_bodies))
    (geo_m, links_m, tb_m), (geo_b, links_b, tb_b) = out
    assert tb_m.shape == tb_b.shape
    np.testing.assert_allclose(geo_m[0], geo_b[0], atol=1e-9)
    # capsule axes agree up to direction (a base-side link's frame is turned by pi about z); spike
    # centres (spiky) and the spring torques pin the roll about the axis
    zm, zb = geo_m[1].reshape(-1, 3, 3)[:, :, 2], geo_b[1].reshape(-1, 3, 3)[:, :, 2]
    np.testing.assert_allclose(np.abs((zm * zb).sum(axis=1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(geo_m[2], geo_b[2], rtol=1e-6)
    np.testing.assert_allclose(links_m, links_b, atol=2e-4)  # measured 0.04 mm apart at 10 us, 4 mm at 1 ms


def _spikes(n_links, spacing, curled=True):
    """A spiky strand's spike capsules at its rest pose: (centres (n, 3), axes (n, 3)), sorted, and the model."""
    t = dataclasses.replace(default_config("reference").targets, n_links=n_links, spike_spacing=spacing,
                            **({} if curled else dict(curl_radius=0.0, spiky_curl_radius=0.0)))
    sc = build_scene(default_config("reference").replace(targets=t), [], 1, "spiky")
    m, d = sc.model, mujoco.MjData(sc.model)
    mujoco.mj_kinematics(m, d)
    g = sc.spike_geoms  # the one strand's
    # about their mean: the root link (at the origin) is the middle one, which sits elsewhere
    # along the stem at an odd link count
    c, a = d.geom_xpos[g] - d.geom_xpos[g].mean(axis=0), d.geom_xmat[g].reshape(-1, 3, 3)[:, :, 2]
    o = np.lexsort(np.round(c, 9).T[::-1])
    return c[o], a[o], m


def test_spike_spacing_keeps_the_spiky_target_when_the_links_change():
    """``spike_spacing`` puts a spike pair every so many mm whatever the link count: at 20 links
    and 5 mm the model is the one-pair-a-link model (``reference``'s); at 10, 8 and 5 links a
    straight stem carries the same 40 spikes at the same places and angles, where one pair a link
    gives 20 / N of them."""
    c20, a20, m20 = _spikes(20, None)
    c, a, m = _spikes(20, 0.005)
    assert m.ngeom == m20.ngeom and len(c) == len(c20) == 40
    np.testing.assert_array_equal(m.geom_pos, m20.geom_pos)
    np.testing.assert_array_equal(m.geom_quat, m20.geom_quat)
    s20, b20, _ = _spikes(20, None, curled=False)
    for n in (10, 8, 5):
        s, b, _ = _spikes(n, 0.005, curled=False)
        np.testing.assert_allclose(s, s20, atol=1e-12)
        np.testing.assert_allclose(np.abs((b * b20).sum(axis=1)), 1.0, atol=1e-12)
        assert len(_spikes(n, None, curled=False)[0]) == 2 * n  # the old layout: a pair a link
    # a spacing that does not divide the length is rounded to one that does (21 pairs: 4.76 mm)
    assert len(_spikes(10, 0.0048, curled=False)[0]) == 2 * 21
    for bad in (0.0, -0.005, float("inf"), float("nan"), 0.2):
        with pytest.raises(ValueError, match="spike_spacing"):
            dataclasses.replace(CFG.targets, spike_spacing=bad)
    with pytest.raises(ValueError, match="not both"):
        dataclasses.replace(CFG.targets, spike_spacing=0.005, spike_every=2)


def _stacked_spiky_pair_contacts(spike_spike_friction):
    """Two straight spiky stems, the second 0.3 mm above the first (every geom overlaps its twin):
    (contact dims by the classes of their two geoms, the model, the spike geoms)."""
    t = dataclasses.replace(CFG.targets, curl_radius=0.0, spiky_curl_radius=0.0,
                            spike_spike_friction=spike_spike_friction)
    sc = build_scene(CFG.replace(targets=t), [], 2, "spiky")
    m, d = sc.model, mujoco.MjData(sc.model)
    a, b = (m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"t{i}_free")] for i in (0, 1))
    d.qpos[a:a + 3], d.qpos[b:b + 3] = [0, 0, 0.02], [0, 0, 0.0203]
    mujoco.mj_forward(m, d)
    links = {int(m.body_geomadr[bd]) for bds in sc.target_bodies for bd in bds}
    assert set(sc.spike_geoms.tolist()) == set(sc.target_geoms.tolist()) - links
    targets, dims = set(sc.target_geoms.tolist()), {}
    for c in d.contact[:d.ncon]:
        if not {c.geom1, c.geom2} <= targets:
            continue  # a stem's end on the container
        pair = tuple(sorted("link" if g in links else "spike" for g in (c.geom1, c.geom2)))
        dims.setdefault(pair, set()).add(int(c.dim))
    return dims, m, sc.spike_geoms


def test_spike_spike_friction_off_makes_only_spike_spike_contacts_frictionless():
    """``spike_spike_friction=False`` gives the spike geoms condim 1; MuJoCo gives a pair the larger
    condim, so only contacts between two spikes lose their friction rows, and a spike keeps its
    friction on a stem.  Built from constructed states: two stacked stems."""
    on, m_on, _ = _stacked_spiky_pair_contacts(True)
    off, m_off, spikes = _stacked_spiky_pair_contacts(False)
    assert set(on) == set(off) == {("link", "link"), ("link", "spike"), ("spike", "spike")}
    assert all(v == {3} for v in on.values())
    assert off == {("link", "link"): {3}, ("link", "spike"): {3}, ("spike", "spike"): {1}}
    assert len(spikes) == 2 * 40 and set(m_off.geom_condim[spikes]) == {1} and set(m_on.geom_condim[spikes]) == {3}
    np.testing.assert_array_equal(m_off.geom_friction, m_on.geom_friction)
    for bad in (0, 1, "no", None):
        with pytest.raises(ValueError, match="spike_spike_friction"):
            dataclasses.replace(CFG.targets, spike_spike_friction=bad)


@pytest.mark.parametrize("curled", [False, True])
def test_strand_settles_without_exploding(curled):
    cfg = CFG if curled else CFG.replace(targets=dataclasses.replace(CFG.targets, curl_radius=0.0))
    sc = build_scene(cfg, [], 1, "non-spiky")
    d = mujoco.MjData(sc.model)
    d.qpos[:3] = [-0.05, 0.09, 0.04]  # strand in its rest shape 40 mm above the floor, beside the container
    d.qpos[3] = 1
    for j in range(CFG.targets.n_links - 1):
        d.qpos[7 + 4 * j] = 1
    mon = HealthMonitor(sc)
    mon.begin(d, "hang")
    mujoco.mj_step(sc.model, d, nstep=800)
    h = mon.end(d)
    assert h.ok, h
    z = d.xpos[sc.target_bodies[0], 2]
    floor = -CFG.container.wall_thickness
    r = CFG.targets.thickness / 2
    assert np.all(z > floor + r - 0.3e-3)  # nothing through the floor
    if curled:  # a helix comes to rest on the floor, its lowest link touching it
        assert abs(z.min() - (floor + r)) < 0.3e-3
        assert np.ptp(z) > 0.005  # and keeps its curl (rest radius 10 mm)
    else:
        assert np.all(np.abs(z - (floor + r)) < 0.3e-3)  # lies on the floor, not through it
        assert np.allclose(d.xpos[sc.target_bodies[0], 1], 0.09, atol=1e-3)  # no sideways drift
    assert np.abs(d.qvel).max() < 0.5


def test_a_grain_hooked_over_the_rim_is_not_in_the_wall_but_one_through_it_is():
    """The wall check reads the grains' centre lines, not their centres of mass: a U hanging over the
    rim (one leg inside, one outside, its base above the rim) has its centre in the wall ring below
    the rim (grid picks were flagged so), yet nothing of it is in the wall; lowered by a centimetre,
    its base runs through the wall."""
    from scipy.spatial.transform import Rotation

    sc = build_scene(CFG, [GrainSpec(2)])
    d = mujoco.MjData(sc.model)
    a = sc.grain_qadr[0]
    # local y (the legs' spacing) radial, local x (legs to base) up: base on top, legs hanging down
    d.qpos[a + 3:a + 7] = Rotation.from_matrix([[0, 1, 0], [0, 0, 1], [1, 0, 0]]).as_quat(scalar_first=True)
    mon = HealthMonitor(sc)
    r_wall, rim = CFG.container.diameter / 2 + CFG.container.wall_thickness / 2, CFG.container.height
    for z, flagged in ((rim - 0.004, 0), (rim - 0.014, 1)):
        d.qpos[a:a + 3] = [r_wall, 0, z]  # base at z + 5 mm, legs 5 mm either side of the wall's middle
        mujoco.mj_kinematics(sc.model, d)
        v = sc.grain_local_vertices[0] @ d.xmat[sc.grain_body[0]].reshape(3, 3).T + d.xpos[sc.grain_body[0]]
        assert np.allclose(sorted(set(np.round(v[:, 0], 6))), [r_wall - 0.005, r_wall + 0.005])  # legs straddle it
        assert np.isclose(v[:, 2].max(), z + 0.005)
        mon.begin(d, "wall")
        assert mon.end(d).grains_in_wall == flagged, z


def test_a_strand_threaded_through_the_wall_is_flagged_one_pressed_into_it_or_draped_over_it_is_not():
    """Strands' stems are checked for the wall (fast spiky pours left strands threaded through
    it, unflagged, until session 14): a straight strand crossing the wall below the rim is in it,
    one whose tip is pressed 2 mm into the inner face (a soft contact, short of the mid-plane)
    or that crosses above the rim (draped) is not, nor one lying inside."""
    from scipy.spatial.transform import Rotation

    from tangle_gym.world.protocol import _chain_qpos

    sc = build_scene(CFG, (), 2, "spiky")
    d = mujoco.MjData(sc.model)
    mon = HealthMonitor(sc)
    tc, r_in, t, rim = CFG.targets, CFG.container.diameter / 2, sc.wall_thickness, CFG.container.height

    def judge(tip_r, z):
        """Strand 0 sloping down along +x (60 mm across, 80 mm up) to its tip at radius ``tip_r``
        and height ``z``; strand 1 the same, mirrored, with its tip 30 mm from the centre and 10 mm
        aside (clear of strand 0)."""
        slope = Rotation.from_euler("y", np.arctan2(0.08, 0.06))  # x turned down by 53 degrees
        u = slope.apply([1.0, 0.0, 0.0])
        tips = np.array([[tip_r, 0.0, z], [-0.03, 0.01, 0.01]])
        dirs = np.array([u, u * [-1, 1, 1]])
        orient = [Rotation.from_matrix(np.stack([np.stack([v, [0, 1, 0], np.cross(v, [0, 1, 0])], 1) for v in dirs]))]
        orient *= tc.n_links
        starts = [tips - (tc.length - j * tc.link_length) * dirs for j in range(tc.n_links)]
        d.qpos[: sc.n_target_qpos] = _chain_qpos(sc, orient, starts)
        mujoco.mj_forward(sc.model, d)  # poses and contacts
        tip = d.xpos[sc.target_bodies[:, -1]] + tc.link_length * d.xmat[sc.target_bodies[:, -1]][:, [0, 3, 6]]
        assert np.allclose(tip, tips, atol=1e-9)  # the tips where they were put
        mon.begin(d, "wall")
        judge.phase = mon.end(d)
        return judge.phase.targets_in_wall

    assert judge(r_in - 0.005, 0.02) == 0  # both inside
    assert judge.phase.deepest_pair == ""  # nothing penetrates
    assert judge(r_in + 0.0015, 0.02) == 0  # tip 2 mm deep in the inner face: short of the mid-plane
    # the report names the deepest contact: strand 0's tip link (its stem or a spike) in a stave
    assert re.fullmatch(rf"t0_{tc.n_links - 1} (stem|spike) / stave\d+", judge.phase.deepest_pair), judge.phase
    assert judge(r_in + t + 0.01, 0.02) == 1  # threaded through the wall
    assert judge(r_in + t / 2 + 0.001, 0.02) == 1  # past the mid-plane: pushed out of the far side
    assert judge(r_in + t + 0.01, rim + tc.thickness) == 0  # draped over the rim
    assert judge(r_in + t + 0.01, rim - 0.025) == 1  # crossing 13 to 19 mm higher: still below the rim


def test_a_pile_cached_before_the_strand_wall_check_is_judged_on_load(tmp_path, monkeypatch):
    """A pile file written before the strands' wall check (no ``targets_in_wall`` in its report)
    is judged on load from its final state, never passed as clean by default."""
    import json

    from tangle_gym.world import World

    cfg = default_config("fast")
    World(cfg, cache_dir=tmp_path).pile(0, "non-spiky", 3)
    (path,) = tmp_path.glob("pile-*.npz")
    with np.load(path) as z:
        files = {k: z[k] for k in z.files}
    phases = json.loads(str(files["health"]))
    assert all(ph["targets_in_wall"] == 0 for ph in phases)
    assert all(0 <= ph["geometric_penetration_ratio"] <= 1 for ph in phases)  # read while it settled
    fresh = World(cfg, cache_dir=tmp_path)
    monkeypatch.setattr(World, "_targets_in_wall", lambda self, *a: pytest.fail("judged a current file"))
    assert fresh.pile(0, "non-spiky", 3).health.ok
    for ph in phases:
        del ph["targets_in_wall"], ph["geometric_penetration_ratio"]
    files["health"] = np.array(json.dumps(phases))
    np.savez(path, **files)
    monkeypatch.setattr(World, "_targets_in_wall", lambda self, n, tt, q: 2 if (n, tt, q.size) == (3, "non-spiky", files["qpos"].size) else -1)
    old = World(cfg, cache_dir=tmp_path).pile(0, "non-spiky", 3)
    assert [ph.targets_in_wall for ph in old.health.phases] == [0] * (len(phases) - 1) + [2]
    assert not old.health.ok and "targets_in_wall=2" in old.health.problems[-1]
    # the geometric reading was not taken then: not measured (NaN), never a clean 0
    assert all(np.isnan(ph.geometric_penetration_ratio) for ph in old.health.phases)
    monkeypatch.undo()
    assert World(cfg, cache_dir=tmp_path)._targets_in_wall(3, "non-spiky", files["qpos"]) == 0  # the real judge


def test_health_monitor_flags_bad_states():
    sc = build_scene(CFG, [GrainSpec(1)])
    d = mujoco.MjData(sc.model)
    a = sc.grain_qadr[0]
    d.qpos[a + 3] = 1
    mon = HealthMonitor(sc)
    d.qpos[a:a + 3] = [0, 0, 0.01]
    d.qvel[sc.grain_dadr[0]] = 50.0
    mon.begin(d, "blowup")
    mujoco.mj_forward(sc.model, d)
    h = mon.end(d)
    assert h.speed_blowup and not h.ok
    d.qvel[:] = 0
    d.qpos[a:a + 3] = [1.0, 0, 0.01]
    mujoco.mj_forward(sc.model, d)
    mon.begin(d, "escaped")
    h = mon.end(d)
    assert h.escaped == 1 and h.escaped_bodies == "g0 at (1.000, 0.000, 0.010) moving 0.000 m/s", h
    assert HealthReport([h]).problems == ["escaped: escaped=1 (g0 at (1.000, 0.000, 0.010) moving 0.000 m/s)"]
    d.qvel[sc.grain_dadr[0]:sc.grain_dadr[0] + 3] = [0.0, 3.0, -4.0]  # one still flying out: its speed is named
    mujoco.mj_forward(sc.model, d)
    mon.begin(d, "escaped")
    h = mon.end(d)
    assert h.escaped_bodies == "g0 at (1.000, 0.000, 0.010) moving 5.000 m/s", h
    d.qvel[:] = 0
    five = build_scene(CFG, [GrainSpec(0)] * 5)  # the report names the first three, counts the rest
    d5 = mujoco.MjData(five.model)
    for k, q in enumerate(five.grain_qadr):
        d5.qpos[q:q + 4] = [0.1 * k, 0.7, 0.01, 1]
    mujoco.mj_forward(five.model, d5)
    m5 = HealthMonitor(five)
    m5.begin(d5, "escaped")
    h5 = m5.end(d5)
    assert h5.escaped == 5 and h5.escaped_bodies == ("g0 at (0.000, 0.700, 0.010) moving 0.000 m/s, g1 at (0.100, 0.700, 0.010) moving 0.000 m/s, "
                                                    "g2 at (0.200, 0.700, 0.010) moving 0.000 m/s and 2 more"), h5
    d.qpos[a:a + 3] = [CFG.container.diameter / 2 + 0.001, 0, 0.01]  # inside the wall ring
    mujoco.mj_forward(sc.model, d)
    mon.begin(d, "wall")
    h = mon.end(d)
    assert h.grains_in_wall == 1
    assert re.fullmatch(r"g0 / stave\d+", h.deepest_pair), h  # the deepest contact is named
    # and the problems say which pair went too deep
    deep = PhaseHealth("lift", max_penetration_ratio=1.234, deepest_pair=h.deepest_pair, penetration_exceeded=True)
    assert HealthReport([deep]).problems == [f"lift: penetration_exceeded (1.23: {h.deepest_pair})"]
    d.qpos[a] = np.nan
    mon.begin(d, "nan")
    assert mon.end(d).nan


@pytest.mark.parametrize("bad", ["qvel", "qacc"])
def test_a_diverged_phase_stops_and_the_later_phases_are_skipped(bad):
    """MuJoCo resets the state by itself on a bad qvel or QACC and only logs a warning: the phase
    stops at the next health sample, the run's later phases are not simulated (a reset state cost
    minutes a pick), and the report says so."""
    sc = build_scene(CFG, [GrainSpec(1)])
    d = mujoco.MjData(sc.model)
    a = sc.grain_qadr[0]
    d.qpos[a:a + 4] = [0, 0, 0.01, 1]
    mujoco.mj_forward(sc.model, d)
    mon, rep = HealthMonitor(sc), HealthReport()
    steps = []

    def control(dd, t):
        steps.append(t)
        if len(steps) == 25:
            if bad == "qvel":
                dd.qvel[sc.grain_dadr[0]] = np.inf
            else:
                dd.xfrc_applied[sc.grain_body[0], 2] = 1e200  # an acceleration beyond MuJoCo's bound
    t = _run(sc, d, mon, "drop", 1.0, rep, control=control)
    assert t < 0.1 and len(steps) < 100  # stopped at the sample after the reset, not after 1,000 steps
    assert _run(sc, d, mon, "lift", 1.0, rep, control=control) == 0.0 and len(steps) < 100
    drop, lift = rep.phases
    assert drop.stopped and drop.warnings and not drop.ok and lift.skipped and not lift.ok and not rep.ok
    assert rep.problems[0].startswith("drop: mjWARN_BAD") and "stopped after" in rep.problems[0]
    assert rep.problems[1] == "lift: skipped (an earlier phase diverged)"
    # a healthy run is not stopped
    d2, rep2 = mujoco.MjData(sc.model), HealthReport()
    d2.qpos[a:a + 4] = [0, 0, 0.01, 1]
    assert _run(sc, d2, HealthMonitor(sc), "drop", 0.1, rep2) == pytest.approx(0.1) and rep2.ok and not rep2.stopped


def test_the_geometric_penetration_reading_is_the_exact_capsule_box_depth():
    """``PhaseHealth.geometric_penetration_ratio`` reads a capsule-box depth from the two geoms'
    poses: a bar laid along stave 0's inner face with its centre line ``delta`` inside it is
    ``(r + delta) / (r + t / 2)`` deep, whatever MuJoCo's contact reports; the alarm reads it only
    where ``HealthConfig.penetration_depth`` is "geometry", and says so."""
    from tangle_gym.world.health import segment_box_distance

    # the segment search against a dense sampling of the same segments
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-0.01, 0.01, (2, 200, 3))
    half = rng.uniform(0.001, 0.005, (200, 3))
    t = np.linspace(0, 1, 20001)[None, :, None]
    q = np.abs(a[:, None] + t * (b - a)[:, None]) - half[:, None]
    dense = (np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)).min(axis=1)
    got = segment_box_distance(a, b, half)
    assert np.all(got <= dense + 1e-12) and np.allclose(got, dense, atol=2e-6)
    assert segment_box_distance(np.array([[0.0, 0, 0.01]]), np.array([[0.0, 0, 0.02]]), np.ones((1, 3)) * 0.002)[0] \
        == pytest.approx(0.008)  # a segment above the box: its lower end's distance

    spec = GrainSpec(0)
    r, t_wall = spec.thickness / 2, CFG.container.wall_thickness
    r_in = CFG.container.diameter / 2
    readings = {}
    for depth_mode in ("contact", "geometry"):
        cfg = CFG.replace(health=dataclasses.replace(CFG.health, penetration_depth=depth_mode))
        sc = build_scene(cfg, [spec])
        d = mujoco.MjData(sc.model)
        a = sc.grain_qadr[0]
        mon = HealthMonitor(sc)
        for delta in (0.0005, 0.0015, 0.00198):
            # the bar along y (its body x turned by 90 degrees about z), its centre line delta into stave 0
            d.qpos[a:a + 7] = [r_in + delta, 0, 0.02, np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]
            mujoco.mj_forward(sc.model, d)
            mon.begin(d, "wall")
            h = mon.end(d)
            assert h.geometric_penetration_ratio == pytest.approx((r + delta) / (r + t_wall / 2), abs=1e-6), (delta, h)
            assert re.fullmatch(r"g0 / stave0", h.geometric_deepest_pair), h
            assert h.penetration_reading == depth_mode
            readings[depth_mode, delta] = h
        # a bar through the wall at 45 degrees: its centre line crosses stave 0's mid-plane, an
        # exact 1.0, which MuJoCo 4.0.1's contact reads 0.44 deep (a radial bar it misses entirely)
        d.qpos[a:a + 7] = [r_in + 0.004, 0, 0.02, np.cos(np.pi / 8), 0, np.sin(np.pi / 8), 0]
        mujoco.mj_forward(sc.model, d)
        mon.begin(d, "through")
        h = mon.end(d)
        assert h.geometric_penetration_ratio == pytest.approx(1.0, abs=1e-6), h
        assert h.penetration_exceeded == (depth_mode == "geometry" or h.max_penetration_ratio > 0.99)
    deep = readings["geometry", 0.00198]
    assert deep.geometric_penetration_ratio > 0.99 and deep.penetration_exceeded
    assert "penetration_exceeded (0.99: g0 / stave0, geometric)" in HealthReport([deep]).problems[0]
    assert not readings["geometry", 0.0015].penetration_exceeded
    for delta in (0.0005, 0.0015, 0.00198):  # the contact reading judges by MuJoCo's depth alone
        h = readings["contact", delta]
        assert h.penetration_exceeded == (h.max_penetration_ratio > CFG.health.max_penetration_ratio)
    with pytest.raises(ValueError, match="penetration_depth"):
        dataclasses.replace(CFG.health, penetration_depth="exact")


@pytest.mark.parametrize("preset", ["fast", "default", "reference"])
def test_placed_strands_start_clear_of_the_container_wall(preset):
    """The pour's placed arcs ("chord") lie inside the container: every stem and spike of 50 and
    of 200 strands clear of the inner face by at least 0.5 mm, no contact with a wall
    stave, and every link a chord of its circle about the axis (its start and end points at the
    same distance from the axis).  The old placement ("tangent") started strands inside the wall."""
    from tangle_gym.world.protocol import place_targets

    cfg = default_config(preset)
    r_in = cfg.container.diameter / 2
    for tt, n in (("spiky", 50), ("non-spiky", 50), ("spiky", 200)):
        sc = build_scene(cfg, (), n, tt)
        m, d = sc.model, mujoco.MjData(sc.model)
        caps = np.flatnonzero(np.isin(m.geom_bodyid, sc.target_bodies.ravel()))
        for seed in range(3):
            d.qpos[: sc.n_target_qpos] = place_targets(sc, np.random.default_rng(seed))
            mujoco.mj_forward(m, d)
            p = d.geom_xpos[caps]
            ax = d.geom_xmat[caps].reshape(-1, 3, 3)[:, :, 2] * m.geom_size[caps, 1:2]
            ends = np.concatenate([p - ax, p + ax])
            reach = np.hypot(ends[:, 0], ends[:, 1]) + np.tile(m.geom_size[caps, 0], 2)
            assert reach.max() < r_in - 0.0005, (preset, tt, n, seed, reach.max() - r_in)
            labels = [HealthMonitor(sc).geom_label(g) for k in range(d.ncon)
                      for g in (d.contact.geom1[k], d.contact.geom2[k])]
            assert not any(lb.startswith("stave") for lb in labels), (preset, tt, seed)
            stems = m.body_geomadr[sc.target_bodies]  # (N_t, n_links): each link's stem
            a = d.geom_xpos[stems] - d.geom_xmat[stems].reshape(*stems.shape, 3, 3)[..., 2] * m.geom_size[stems, 1:2]
            b = d.geom_xpos[stems] + d.geom_xmat[stems].reshape(*stems.shape, 3, 3)[..., 2] * m.geom_size[stems, 1:2]
            ra, rb = np.hypot(a[..., 0], a[..., 1]), np.hypot(b[..., 0], b[..., 1])
            assert np.abs(ra - rb).max() < 2e-4  # chords (pitch waviness aside); tangent: up to ~4 mm
    old = cfg.replace(targets=dataclasses.replace(cfg.targets, arc_start="tangent"))
    sc = build_scene(old, (), 50, "spiky")
    d = mujoco.MjData(sc.model)
    d.qpos[: sc.n_target_qpos] = place_targets(sc, np.random.default_rng(0))
    mujoco.mj_forward(sc.model, d)
    mon = HealthMonitor(sc)
    labels = [mon.geom_label(g) for k in range(d.ncon) for g in (d.contact.geom1[k], d.contact.geom2[k])]
    assert any(lb.startswith("stave") for lb in labels)  # the old placement: spikes in the wall


@pytest.mark.slow
def test_the_largest_target_scene_of_every_preset_builds():
    """400 strands (the most ``make_pile`` takes) at ``reference``'s 20 links: MuJoCo's own arena
    size, quadratic in the degrees of freedom, asked for about 27 GB and the compile failed
    ("Could not allocate memory"); the scene sets 64 MB + 100 kB a body instead."""
    from tangle_gym.world.protocol import place_targets

    for preset in ("reference", "fast"):
        cfg = default_config(preset)
        sc = build_scene(cfg, (), 400, "non-spiky")
        assert sc.model.narena == int(64e6 + 1e5 * 400 * cfg.targets.n_links)
        d = mujoco.MjData(sc.model)
        d.qpos[: sc.n_target_qpos] = place_targets(sc, np.random.default_rng(0))  # as a pour starts
        mujoco.mj_step(sc.model, d)
        assert not d.warning[int(mujoco.mjtWarning.mjWARN_CNSTRFULL)].number and np.isfinite(d.qacc).all()


def test_pile_generation_vectorised_and_cached(tmp_path):
    w = World("fast", cache_dir=tmp_path)
    p1 = w.pile(0, "non-spiky", 6)
    assert p1.health.ok, p1.health.problems
    assert 0 < p1.top < CFG.container.height
    assert w.pile(0, "non-spiky", 6) is p1 and w.pile_hits == 1
    files = list(tmp_path.glob("pile-*.npz"))
    assert len(files) == 1
    w2 = World("fast", cache_dir=tmp_path)  # a fresh process reads the disk cache
    p2 = w2.pile(0, "non-spiky", 6)
    assert w2.pile_misses == 0
    np.testing.assert_array_equal(p2.qpos, p1.qpos)
    # the fingerprint is the settled state's, bit for bit: the disk copy's is the pile's, and one
    # ulp anywhere in the state changes it
    assert p2.fingerprint == p1.fingerprint and len(p1.fingerprint) == 16
    nudged = p1.qpos.copy()
    nudged[-1] = np.nextafter(nudged[-1], np.inf)
    assert dataclasses.replace(p1, qpos=nudged).fingerprint != p1.fingerprint
    # the pile's own health report comes back from disk, phase by phase (not a summary)
    assert [ph.to_dict() for ph in p2.health.phases] == [ph.to_dict() for ph in p1.health.phases]
    bad = dataclasses.replace(p1, key="unhealthy", health=HealthReport(
        [PhaseHealth("pour", penetration_exceeded=True, escaped=np.int64(2), max_penetration_ratio=np.float64(0.995))]))
    w._save(bad)
    assert World("fast", cache_dir=tmp_path)._load("unhealthy").health.problems == bad.health.problems
    # a different seed gives a different pile; the same seed, uncached, the same one
    assert not np.allclose(w.pile(1, "non-spiky", 6).qpos, p1.qpos)
    assert w.pile(1, "non-spiky", 6).fingerprint != p1.fingerprint
    np.testing.assert_array_equal(make_pile(CFG, 6, "non-spiky", 0).qpos, p1.qpos)
    assert make_pile(CFG, 6, "non-spiky", 0).fingerprint == p1.fingerprint
    with pytest.raises(ValueError):
        w.pile(0, "curly", 6)
    with pytest.raises(ValueError):
        w.pile(0, "spiky", 0)


def test_the_drop_ends_once_the_grains_are_still_and_not_before_its_shortest_time():
    """The drop runs at least ``drop_settle_time`` after the last layer's release and then until
    no grain moves faster than ``drop_still_speed``: a looser speed ends it sooner, a stricter one
    later.  ``drop_still_speed`` acts in the pick only: the same pile serves every value."""
    # a short shortest time (20 ms), so that the grains still move when it is up
    base = CFG.replace(protocol=dataclasses.replace(CFG.protocol, drop_settle_time=0.02))
    pile = World(base).pile(0, "non-spiky", 4)
    params = PickParams(GrainSpec(4), grain_count=6, drop_height=0.05)

    def drop_time(**protocol):
        cfg = base.replace(protocol=dataclasses.replace(base.protocol, **protocol))
        if "drop_settle_time" in protocol:  # an older knob, in the pile key too (its pour is the same)
            p = World(cfg).pile(0, "non-spiky", 4)
            np.testing.assert_array_equal(p.qpos, pile.qpos)
        else:  # a pick-only knob: the same pile serves
            assert cfg.pile_key(4, "non-spiky", 0) == pile.key and (cfg.key() != base.key()) == (cfg != base)
            p = pile
        res = pick(cfg, p, params, seed=0)
        # the drop's time is what is measured: its phase must be healthy and nothing stopped.  The
        # later phases are judged too, but not here: on an AVX-512 EPYC (session 38) this 6-grain
        # pick's approach passes the penetration alarm (a ratio just over its 0.99: a stem under a
        # grain box) with a 120 ms drop, where session 37's run of the same code stayed under it;
        # the report flags it, as it should
        drop = next(ph for ph in res.health.phases if ph.phase == "drop")
        assert drop.ok and not res.health.stopped, res.health.problems
        return res.phase_times["drop"]

    loose, still, strict = (drop_time(drop_still_speed=v) for v in (10.0, CFG.protocol.drop_still_speed, 1e-4))
    assert loose < still < strict
    # with a loose speed the drop lasts its shortest time, to within the 10 steps between two
    # checks of the grains' speeds (at most 10 ms)
    for shortest in (0.02, 0.12):
        t = loose if shortest == 0.02 else drop_time(drop_still_speed=10.0, drop_settle_time=shortest)
        assert shortest <= t < shortest + _SAMPLE_EVERY * CFG.solver.timestep, (shortest, t)


def test_pick_params_validation():
    g = GrainSpec(4)
    for bad in (dict(grain_count=0), dict(grain_count=201), dict(drop_height=-0.1), dict(drop_height=np.nan),
                dict(energise_delay=5.0), dict(dwell=-1.0), dict(magnet_strength=1e6)):
        with pytest.raises(ValueError):
            PickParams(g, **bad)
    with pytest.raises(TypeError):
        PickParams(4)


def test_pick_is_deterministic_and_healthy():
    w = World("fast")
    pile = w.pile(0, "spiky", 8)
    params = PickParams(GrainSpec(4), grain_count=15)
    r1 = w.pick(pile, params, seed=3)
    r2 = w.pick(pile, params, seed=3)
    np.testing.assert_array_equal(r1.picked, r2.picked)
    np.testing.assert_array_equal(r1.final_qpos, r2.final_qpos)
    h = r1.health
    for p in h.phases:
        assert not p.nan and not p.warnings and not p.escaped and not p.below_floor, h.problems
    assert r1.grains_lifted + r1.grains_lost == 15
    assert r1.grains_lifted > 10  # the magnet holds most grains
    # the picked set follows the rule from the final positions: above the rim, off the pile
    above = r1.target_link_pos[..., 2].min(1) > r1.rim_height + 0.005
    np.testing.assert_array_equal(r1.picked, above & ~r1.on_pile)
    assert not (r1.on_pile & ~above).any()


def _old_count(cfg):
    """``cfg`` counted and lifted as every pick until session 35: the ``"rim"`` rule, the lift
    measured from the rim."""
    return cfg.replace(protocol=dataclasses.replace(cfg.protocol, pick_rule="rim"),
                       magnet=dataclasses.replace(cfg.magnet, lift_from="rim"))


def test_strands_lying_on_a_pile_above_the_rim_are_not_picked_by_the_clear_rule():
    """A pile that heaps above the rim has strands whose links are all 5 mm above it before any
    pick: the old ``"rim"`` rule counts them, ``on_pile`` finds them (they touch the strands
    under them), and the presets' ``"clear"`` does not count them.  With the magnet off nothing
    is lifted, so every strand the rim rule counts is one of them.  In the usual container, on a
    pick whose lifted strands hang clear of the rest, the two rules agree."""
    low = CFG.replace(container=dataclasses.replace(CFG.container, diameter=0.05, height=0.003))
    assert low.protocol.pick_rule == "clear" and all(default_config(p).protocol.pick_rule == "clear" for p in PRESETS)
    pile = World(low).pile(0, "spiky", 16)
    off = PickParams(GrainSpec(4), grain_count=6, drop_height=0.02, magnet_strength=0.0)
    old = _old_count(low)
    rim = pick(old, pile, off, seed=0)
    assert rim.health.ok, rim.health.problems
    assert rim.n_picked >= 3 and rim.n_on_pile == rim.n_picked  # all lying on the pile, none lifted
    np.testing.assert_array_equal(rim.on_pile, rim.picked)
    assert old.pile_key(16, "spiky", 0) == pile.key and old.key() != low.key()  # a pick-only rule
    r = pick(low.replace(magnet=old.magnet), pile, off, seed=0)  # the same lift, the other rule
    assert r.n_picked == 0 and r.n_on_pile == rim.n_on_pile
    np.testing.assert_array_equal(r.final_qpos, rim.final_qpos)
    # the usual container (the pile below the rim): here the lifted strands hang clear, and both
    # rules count them
    w = World("fast")
    p8 = w.pile(0, "spiky", 8)
    params = PickParams(GrainSpec(4), grain_count=30)
    r_clear = w.pick(p8, params, seed=2)
    r_rim = pick(_old_count(w.cfg), p8, params, seed=2)
    assert r_rim.n_picked > 0 and r_rim.n_on_pile == r_clear.n_on_pile == 0
    np.testing.assert_array_equal(r_clear.picked, r_rim.picked)
    with pytest.raises(ValueError, match="pick_rule"):
        dataclasses.replace(CFG.protocol, pick_rule="top")


def test_on_pile_is_what_the_floor_or_the_container_holds_up_through_strands():
    """``on_pile`` on constructed states: straight strands stacked on the floor are all on the pile
    (each rests on the one below), a pair touching each other in mid-air is not (a lifted strand
    hanging below the rim does not ground the ones it touches), and a strand whose ends touch the
    container wall is (in a container as wide as a strand is long)."""
    from scipy.spatial.transform import Rotation

    from tangle_gym.world.protocol import _chain_qpos, on_pile

    def state(diameter, zs):
        cfg = CFG.replace(container=dataclasses.replace(CFG.container, diameter=diameter))
        sc = build_scene(cfg, [], len(zs), "non-spiky")
        d = mujoco.MjData(sc.model)
        nl, l = cfg.targets.n_links, cfg.targets.link_length
        start = np.column_stack([np.full(len(zs), -nl * l / 2), np.zeros(len(zs)), zs])
        d.qpos[: sc.n_target_qpos] = _chain_qpos(sc, [Rotation.identity(len(zs))] * nl,
                                                  [start + [k * l, 0, 0] for k in range(nl)])
        return sc, d

    r = CFG.targets.thickness / 2
    zs = [0.98 * r, 2.9 * r, 4.8 * r, 0.03, 0.03 + 1.9 * r]  # a stack of three on the floor, a pair in the air
    sc, d = state(0.2, zs)
    assert on_pile(sc, d, np.ones(5, bool)).tolist() == [True, True, True, False, False]
    # the pair's lower strand below the rim, so not a candidate: it does not ground its partner
    assert on_pile(sc, d, np.array([False, True, True, False, True])).tolist() == [False, True, True, False, False]
    assert not on_pile(sc, d, np.zeros(5, bool)).any()
    sc, d = state(CFG.targets.length, [0.03, 0.03 + 1.9 * r])  # the lower strand's ends on the wall
    assert on_pile(sc, d, np.array([False, True])).tolist() == [False, True]


def test_the_lift_ends_above_a_pile_heaped_over_the_rim_and_where_it_did_below_the_rim():
    """``MagnetConfig.lift_from="pile"`` (every preset): the lift ends ``lift_height`` above the
    higher of the rim and the settled pile's top.  Over a pile heaped above the rim the magnet
    ends higher than with ``"rim"``; over a pile below the rim the two picks are the same
    simulation, bit for bit (so the rows of such piles would not move)."""
    low = CFG.replace(container=dataclasses.replace(CFG.container, diameter=0.05, height=0.003))
    pile = World(low).pile(0, "spiky", 16)
    params = PickParams(GrainSpec(4), grain_count=6, drop_height=0.02)
    mi = build_scene(low, [params.grain] * 6, 16, "spiky", magnet=True).magnet_mocap
    assert pile.top > low.container.height + 0.01
    top = pick(low, pile, params, seed=0)
    rim = pick(low.replace(magnet=dataclasses.replace(low.magnet, lift_from="rim")), pile, params, seed=0)
    # (the control sets the height at the start of each step, and the duration is rounded to steps:
    # the lift ends within two steps' travel of its end, 0.4 m/s x the timestep each)
    step = low.magnet.lift_speed * low.solver.timestep
    assert top.final_mocap[mi, 2] == pytest.approx(pile.top + low.magnet.lift_height, abs=2 * step)
    assert rim.final_mocap[mi, 2] == pytest.approx(low.container.height + low.magnet.lift_height, abs=2 * step)
    assert top.health.ok and rim.health.ok, (top.health.problems, rim.health.problems)
    w = World("fast")
    p8 = w.pile(0, "spiky", 8)
    assert p8.top < w.cfg.container.height
    params = PickParams(GrainSpec(4), grain_count=30)
    a = w.pick(p8, params, seed=2)
    b = pick(w.cfg.replace(magnet=dataclasses.replace(w.cfg.magnet, lift_from="rim")), p8, params, seed=2)
    np.testing.assert_array_equal(a.final_qpos, b.final_qpos)
    np.testing.assert_array_equal(a.picked, b.picked)
    with pytest.raises(ValueError, match="lift_from"):
        dataclasses.replace(CFG.magnet, lift_from="top")


def test_a_pick_is_the_same_from_the_disk_cache_and_after_other_picks(tmp_path):
    """What the resumable grid relies on: a worker that loads a pile from disk, or that picked other
    cells before, picks what a fresh process that built the pile picks."""
    w = World("fast", cache_dir=tmp_path)
    pile = w.pile(0, "spiky", 8)
    params = PickParams(GrainSpec(4), grain_count=15)
    w.pick(pile, PickParams(GrainSpec(0), grain_count=20), seed=1)  # other cells first, another pile too
    w.pick(w.pile(1, "spiky", 8), PickParams(GrainSpec(2), grain_count=15), seed=2)
    r1 = w.pick(pile, params, seed=3)
    w2 = World("fast", cache_dir=tmp_path)
    r2 = w2.pick(w2.pile(0, "spiky", 8), params, seed=3)
    assert w2.pile_misses == 0  # read from disk, not built again
    np.testing.assert_array_equal(r1.final_qpos, r2.final_qpos)
    assert r1.sim_time == r2.sim_time and r1.grains_lifted == r2.grains_lifted


def test_magnet_off_picks_nothing():
    w = World("fast")
    pile = w.pile(0, "spiky", 8)
    r = w.pick(pile, PickParams(GrainSpec(4), grain_count=15, magnet_strength=0.0), seed=3)
    assert r.n_picked == 0 and r.grains_lifted == 0


@pytest.mark.slow
def test_type4_picks_more_than_type0():
    """The paper's central result on a small scene, summed over the same seeds."""
    w = World("fast")
    tot = {0: 0, 4: 0}
    for seed in range(3):
        pile = w.pile(seed, "spiky", 30)
        for nc in tot:
            tot[nc] += w.pick(pile, PickParams(GrainSpec(nc), grain_count=50), seed=seed).n_picked
    assert tot[4] > tot[0], tot


@pytest.mark.slow
@pytest.mark.parametrize("case", HARD_CASES, ids=[c.name for c in HARD_CASES])
def test_hard_cases_stay_sane(case):
    pile, r = run_hard_case(World("fast"), case)
    for p in pile.health.phases + r.health.phases:
        assert not p.nan and not p.warnings, (case.name, p)
        assert p.escaped == 0 and p.below_floor == 0 and p.grains_in_wall == 0, (case.name, p)
        assert p.targets_in_wall == 0, (case.name, p)  # no strand threaded through the wall
        assert not p.speed_blowup, (case.name, p)
    # penetration near the tunnelling point is reported (benchmarks/stress.py, and as unhealthy in the
    # result), not asserted: the strongest magnet squeezes grains to it at fast (1.00 of the
    # half-thicknesses at pick physics 0.3.0) and to 0.94 at default (measured, docs/performance.md)


# ----------------------------------------------------------------------------- validation measures
def test_elastica_matches_small_deflection_limit_and_hangs_for_soft_strands():
    from tangle_gym.world.validation import elastica_cantilever

    L, q = 0.1, 7.7e-3
    _, x, z = elastica_cantilever(L, 1.0, q)  # stiff: q L^4 / 8 EI
    assert -z[-1] == pytest.approx(q * L**4 / 8, rel=1e-3)
    _, x, z = elastica_cantilever(L, 2e-7, q)  # a yarn strand hangs steeply but keeps its length
    assert x[-1] < 0.4 * L and -z[-1] > 0.85 * L
    assert np.hypot(np.diff(x), np.diff(z)).sum() == pytest.approx(L, rel=1e-4)
    with pytest.raises(ValueError):
        elastica_cantilever(-1, 1, 1)


def test_cantilever_sag_converges_to_the_elastica_with_more_links():
    from tangle_gym.world.validation import cantilever_sag

    cfg = default_config("default")
    errs = []
    for n in (5, 10, 20):
        r = cantilever_sag(cfg.replace(targets=dataclasses.replace(cfg.targets, n_links=n)), "non-spiky")
        assert r.residual_speed < 1e-3  # static
        errs.append(r.relative_error)
    # first order in the link length: the error halves when the links halve (measured at
    # EI 2e-7: 0.23, 0.10, 0.05; at EI 2e-6: 0.34, 0.17, 0.087)
    assert errs[0] / errs[1] > 1.7 and errs[1] / errs[2] > 1.7 and errs[2] < 0.1, errs
    with pytest.raises(ValueError, match="target type"):
        cantilever_sag(cfg, "curly")


def test_settled_pile_does_not_gain_energy():
    from tangle_gym.world.validation import settling_energy_gain

    # Measured at 8 spiky strands, seeds 0-3, as the height the pile could be lifted by with the
    # energy gained in 0.2 s: reference 0, 0, 0, 0 mm; default 0, 0.96, 0, 0.17 mm (30 iterations;
    # 0, 5.7, 0, 0.7 mm at 10); fast 3.2, 1.4, 0, 0.8 mm (unconverged contact forces giving back stored penetration; reported by
    # benchmarks/speed_vs_error.py).  The converged preset gains nothing; a numerical blow-up
    # gains orders of magnitude more than a centimetre.
    for preset, bound in (("reference", 0.5e-3), ("default", 3e-3)):
        w = World(preset)
        for seed in (0, 1):
            out = settling_energy_gain(w.cfg, w.pile(seed, "spiky", 8), duration=0.2)
            assert out["gain_lift"] < bound, (preset, seed, out)


def test_approach_stops_where_the_disk_presses_into_something():
    """A disk told to press 40 mm into the cluster holds its height once anything under it is pressed
    in deeper than ``stop_penetration``; with the stop disabled it pushes on into the pile
    (measured: 0.9 mm deepest with the stop, 2.1 mm and ``penetration_exceeded`` without)."""
    deepest = {}
    for stop in (0.001, 1.0):
        cfg = CFG.replace(magnet=dataclasses.replace(CFG.magnet, press_depth=0.04, stop_penetration=stop))
        w = World(cfg)
        pile = w.pile(0, "non-spiky", 8)
        worst = [0.0]

        def obs(phase, scene, d):
            if phase != "approach" or not d.ncon:
                return
            c, n = d.contact, d.ncon
            sel = (c.geom1[:n] == scene.magnet_geom) | (c.geom2[:n] == scene.magnet_geom)
            if sel.any():
                worst[0] = max(worst[0], float(-c.dist[:n][sel].min()))

        w.pick(pile, PickParams(GrainSpec(4), grain_count=50), seed=0, observer=obs)
        deepest[stop] = worst[0]
    assert deepest[0.001] < 1.5e-3, deepest  # the threshold plus a step or two of descent (0.15 mm each)
    assert deepest[1.0] > 1.5e-3, deepest


def test_freezing_what_the_lift_left_behind_keeps_the_count_and_restores_the_model():
    """``freeze_left_behind`` takes the pile the cluster has left out of the lift and the hold:
    the same picked set as without it, frozen targets never picked and inside the container,
    and the cached scene gets its contacts and iterations back."""
    # the magnet starts 20 mm up (fast's until session 19: with 5 mm this pile and seed pick nothing)
    on = CFG.replace(protocol=dataclasses.replace(CFG.protocol, freeze_left_behind=True),
                     solver=dataclasses.replace(CFG.solver, settle_iterations=8),
                     magnet=dataclasses.replace(CFG.magnet, start_clearance=0.02))
    off = on.replace(protocol=dataclasses.replace(on.protocol, freeze_left_behind=False))
    params = PickParams(GrainSpec(4), grain_count=15)
    w_on, w_off = World(on), World(off)
    # a non-spiky pile since session 30: with reference's spikes `fast` lifts nothing from the
    # spiky pile 0 with seed 1 (it lifted 4 or 11 of 12 with half as many)
    pile = w_off.pile(1, "non-spiky", 12)
    # how many freeze is the chaotic pick's, so the machine's: 4 of the 12 frozen and 8 picked on
    # session 30's machine (README, "Determinism, and its limit")
    r_off = w_off.pick(pile, params, seed=1)
    pile_on = dataclasses.replace(pile, key=on.pile_key(12, "non-spiky", 1))
    scene = w_on.scene(pile_on, params)
    contype, body_contype = scene.model.geom_contype.copy(), scene.model.body_contype.copy()
    r_on = w_on.pick(pile_on, params, seed=1)
    assert r_on.left_behind.any() and r_on.picked.any()  # the test would pass vacuously if nothing froze
    assert not (r_on.left_behind & r_on.picked).any()
    assert (r_on.target_link_pos[r_on.left_behind][..., 2].min(axis=1) < on.container.height).all()
    np.testing.assert_array_equal(r_on.picked, r_off.picked)
    assert not r_off.left_behind.any()
    np.testing.assert_array_equal(scene.model.geom_contype, contype)
    np.testing.assert_array_equal(scene.model.body_contype, body_contype)
    assert scene.model.opt.iterations == on.solver.iterations
    assert r_on.health.ok, r_on.health.problems


def test_left_behind_rule_on_constructed_states():
    """The freeze rule on hand-made states: strands on the floor and one leaning on the wall
    above the rim, the cluster (a grain under the disk) high above.  The leaning strand is left
    behind too (before session 6 it kept the whole pile unfrozen through the hold); a strand
    entirely above the rim is never frozen (frozen, it could count as picked)."""
    from scipy.spatial.transform import Rotation

    from tangle_gym.world.protocol import _grain_extent, _LeftBehind
    from tangle_gym.world.scene import target_root

    def state(strands):
        sc = build_scene(CFG, [GrainSpec(4)], n_targets=len(strands), target_type="non-spiky", magnet=True)
        m, d = sc.model, mujoco.MjData(sc.model)
        mujoco.mj_resetData(m, d)  # ball joints at identity: straight strands
        for i, (pos, quat) in enumerate(strands):
            a = m.jnt_qposadr[m.body_jntadr[sc.target_bodies[i, target_root(CFG)]]]
            d.qpos[a:a + 7] = [*pos, *quat]
        a = sc.grain_qadr[0]
        d.qpos[a:a + 7] = [0, 0, 0.20, 1, 0, 0, 0]
        d.mocap_pos[sc.magnet_mocap] = [0, 0, 0.205]
        mujoco.mj_forward(m, d)
        fr = _LeftBehind(sc, _grain_extent(sc))
        fr.update(d, 0.205)
        z = d.xipos[sc.target_bodies][..., 2]
        return fr.frozen[m.body_treeid[sc.target_bodies[:, 0]]], z

    flat = [1, 0, 0, 0]
    upright = Rotation.from_euler("y", -90, degrees=True).as_quat(scalar_first=True)  # strand along z
    frozen, z = state([([0, -0.02, 0.002], flat), ([0, 0.02, 0.002], flat), ([0.03, 0, 0.045], upright)])
    assert z[2].max() > CFG.container.height > z[2].min()  # the leaning strand sticks out above the rim
    assert frozen.all()
    frozen, z = state([([0, -0.02, 0.002], flat), ([0, 0.02, 0.002], flat), ([0, 0, 0.14], flat)])
    assert z[2].min() > CFG.container.height
    assert frozen.tolist() == [True, True, False]


def test_another_mujoco_version_gets_other_keys(monkeypatch):
    """A pile or a result row simulated by one MuJoCo is never taken for another's: the
    version enters every key, except the recorded one's (whose keys the caches and docs/data
    rows carry)."""
    from tangle_gym.world import config as C

    ref = default_config("reference")
    monkeypatch.setattr(C.mujoco, "__version__", C.RECORDED_MUJOCO)
    recorded = (ref.key(), ref.settle_key(), ref.pile_key(50, "spiky", 0))
    monkeypatch.setattr(C.mujoco, "__version__", "4.1.0")
    other = (ref.key(), ref.settle_key(), ref.pile_key(50, "spiky", 0))
    assert all(a != b for a, b in zip(recorded, other))
    monkeypatch.setattr(C.mujoco, "__version__", "4.2.0")
    assert all(a != b for a, b in zip(other, (ref.key(), ref.settle_key(), ref.pile_key(50, "spiky", 0))))


def test_strand_wall_thickness_acts_on_scenes_with_targets_and_their_keys_only():
    """``fast`` pours its piles between 8 mm staves: scenes with targets get them (and the health
    checks read them), granular scenes keep ``wall_thickness``, and so do the granular runs' keys;
    the pile and pick keys move."""
    fast = default_config("fast")
    plain = fast.replace(container=dataclasses.replace(fast.container, strand_wall_thickness=None))
    assert fast.container.strand_wall_thickness == 0.008 and fast.container.wall_thickness == 0.004
    for n_targets, wall in ((2, 0.008), (0, 0.004)):
        sc = build_scene(fast, [GrainSpec(1)], n_targets, "spiky")
        staves = [g for g in range(sc.model.ngeom) if (sc.model.geom(g).name or "").startswith("stave")]
        assert len(staves) == fast.container.n_staves and sc.wall_thickness == wall
        assert np.allclose(sc.model.geom_size[staves, 0], wall / 2)
        r = np.hypot(*sc.model.geom_pos[staves, :2].T)  # inner faces where they were
        assert np.allclose(r - wall / 2, fast.container.diameter / 2)
    assert fast.settle_key() == plain.settle_key()
    assert fast.pile_key(30, "spiky", 0) != plain.pile_key(30, "spiky", 0) and fast.key() != plain.key()
    with pytest.raises(ValueError, match="strand_wall_thickness"):
        dataclasses.replace(fast.container, strand_wall_thickness=0.0)


def test_spike_spacing_enters_the_spiky_keys_only_where_it_changes_the_stems():
    """A ``spike_spacing`` that lays the spikes out as one pair a link does hashes as None
    (``reference``'s 20 links at 5 mm: its piles and rows kept their keys); one that does not
    (``default``'s 10 links) changes the keys of spiky piles and picks only: the non-spiky ones
    and the granular runs' keep theirs."""
    ref, de = default_config("reference"), default_config("default")

    def spacing(cfg, v):
        return cfg.replace(targets=dataclasses.replace(cfg.targets, spike_spacing=v))

    assert ref.targets.spike_spacing == de.targets.spike_spacing == 0.005
    assert spacing(ref, None).key() == ref.key()
    assert spacing(ref, None).pile_key(50, "spiky", 0) == ref.pile_key(50, "spiky", 0)
    old = spacing(de, None)
    assert de.key() == de.key(target_type="spiky") != old.key()
    assert de.pile_key(50, "spiky", 0) != old.pile_key(50, "spiky", 0)
    assert de.key(target_type="non-spiky") == old.key(target_type="non-spiky") == old.key()
    assert de.pile_key(50, "non-spiky", 0) == old.pile_key(50, "non-spiky", 0)
    assert de.settle_key() == old.settle_key()
    assert spacing(de, 0.010).key() == old.key()  # a pair every 10 mm on 10 links: a pair a link
    assert spacing(de, 0.004).key() not in (de.key(), old.key())


def test_config_fields_at_their_neutral_value_leave_the_key_alone(monkeypatch):
    """Knobs added after results were recorded enter the keys only when used, so that the
    reference preset's cached piles and result rows stay valid (and stay apart from users');
    pick-only knobs never enter the settle key (piles, granular runs)."""
    from tangle_gym.world import config as C

    ref = default_config("reference")

    def changed(sub, name, value):
        return ref.replace(**{sub: dataclasses.replace(getattr(ref, sub), **{name: value})})

    def other(v):
        if isinstance(v, str):  # the string knobs: HealthConfig.penetration_depth, TargetConfig.arc_start
            return {"contact": "geometry", "tangent": "chord", "chord": "tangent", "rim": "clear", "clear": "rim",
                    "pile": "rim"}[v]
        return 7 if v is None else (not v) if isinstance(v, bool) else 2 * v + 1

    # knobs whose neutral (old) value the presets left on purpose (a fix): the old value must
    # still give the old keys, and the new one others
    adopted = {("targets", "arc_start"): "chord", ("health", "penetration_depth"): "geometry"}
    for (sub, name), neutral in C._KEY_NEUTRAL.items():
        if (sub, name) in C._NOT_IN_SETTLE or (sub, name) == ("targets", "spike_spacing"):
            continue  # spike_spacing hashes by the layout it makes: the test above
        if (sub, name) in adopted:
            assert getattr(getattr(ref, sub), name) == adopted[sub, name]
            used = changed(sub, name, neutral)
        else:
            assert getattr(getattr(ref, sub), name) == neutral
            used = changed(sub, name, other(0.004 if neutral is None and sub == "container" else neutral))
        assert used.key() != ref.key() and used.pile_key(50, "spiky", 0) != ref.pile_key(50, "spiky", 0), (sub, name)
        # pile-only fields stay out of the granular runs' key
        assert (used.settle_key() == ref.settle_key()) == ((sub, name) in C._PILE_ONLY), (sub, name)
    for (sub, name), pinned in C._NOT_IN_SETTLE.items():
        used = changed(sub, name, other(getattr(getattr(ref, sub), name)))
        assert used.settle_key() == ref.settle_key() and used.pile_key(50, "spiky", 0) == ref.pile_key(50, "spiky", 0)
        assert used.key() != ref.key(), (sub, name)
    assert changed("magnet", "strength", 5.0).settle_key() != ref.settle_key()  # the pinned list only
    # the settle key the reference piles and every granular row were recorded with (until 0.2.0
    # the one key of everything), and the pick key of pick physics 0.3.0; a physics bump moves
    # one of them on purpose, and then its pin moves with it
    if (C.SETTLE_PHYSICS, C.PICK_PHYSICS, C.RECORDED_MUJOCO) == ("0.2.0", "0.3.0", "4.0.1"):
        old = _old_count(ref.replace(health=dataclasses.replace(ref.health, penetration_depth="contact")))
        with monkeypatch.context() as mp:  # the keys every row of MuJoCo 4.0.1 carries, still reachable
            mp.setattr(C.mujoco, "__version__", "4.0.1")
            assert old.settle_key() == "349df957feac6f41de30"
            # pick physics 0.3.0's key of the piles poured until session 17 ("tangent") and that
            # of the "chord" pour of session 17
            assert old.replace(targets=dataclasses.replace(old.targets, arc_start="tangent")).key() == "068640f9cef1f57da880"
            assert old.key() == "555eb23d01368b6445bd"
            # the pinned MuJoCo's (4.1.0, session 18), with the geometric penetration alarm
            mp.setattr(C.mujoco, "__version__", "4.1.0")
            # the count and lift of every pick until session 35 ("rim"): the recorded rows' key
            assert (ref.settle_key(), _old_count(ref).key()) == ("58db103480b64ddbc886", "3c0f36d1c4596d0d011f")
            assert ref.key() != _old_count(ref).key()
    with pytest.raises(ValueError, match="arc_start"):
        dataclasses.replace(CFG.targets, arc_start="tangential")
    with pytest.raises(ValueError):
        dataclasses.replace(CFG.solver, settle_iterations=0)
    with pytest.raises(ValueError, match="impact_iterations"):
        dataclasses.replace(CFG.solver, impact_iterations=0)
    for bad in (float("nan"), 0.0, -1.0):
        with pytest.raises(ValueError, match="impratio"):
            dataclasses.replace(CFG.solver, impratio=bad)
    for bad in (-1, 2.5):
        with pytest.raises(ValueError, match="noslip_iterations"):
            dataclasses.replace(CFG.solver, noslip_iterations=bad)
    for bad in (1, "yes", None):
        with pytest.raises(ValueError, match="drop_in_layers"):
            dataclasses.replace(CFG.protocol, drop_in_layers=bad)
    # the friction probes reach MuJoCo's options
    m = new_spec(CFG.replace(solver=dataclasses.replace(CFG.solver, impratio=10.0, noslip_iterations=4))).compile()
    assert (m.opt.impratio, m.opt.noslip_iterations) == (10.0, 4)


def test_a_layered_drop_lets_every_grain_fall_about_the_drop_height():
    """``ProtocolConfig.drop_in_layers``: a tall column (100 type-3 grains: 20 layers, 0.37 m) released
    at once lands its top grains at about 3 m/s; a layer at a time, from the drop height above what
    was released before, no grain goes much faster than the 1.4 m/s of a 0.1 m fall.  Every
    grain is released and lands (none left hanging in the column), and the cached scene gets its
    contacts back."""
    assert CFG.protocol.drop_in_layers and all(default_config(p).protocol.drop_in_layers for p in PRESETS)
    column = CFG.replace(protocol=dataclasses.replace(CFG.protocol, drop_in_layers=False))
    speed, tops = {}, {}
    for cfg in (column, CFG):
        w = World(cfg)
        pile = w.pile(0, "spiky", 6)
        params = PickParams(GrainSpec(3), grain_count=100)
        scene = w.scene(pile, params)
        contype = scene.model.geom_contype.copy()
        seen = []
        r = w.pick(pile, params, seed=0, observer=lambda ph, sc, d: seen.append(
            float(_grain_tops(sc, d).max())) if ph == "approach" else None)
        drop = next(ph for ph in r.health.phases if ph.phase == "drop")
        assert drop.ok and np.array_equal(scene.model.geom_contype, contype)
        speed[cfg.protocol.drop_in_layers] = drop.max_speed
        tops[cfg.protocol.drop_in_layers] = seen[0]
    assert speed[False] > 2.7 and speed[True] < 2.2, speed
    # after the drop the grains lie on the pile, not in the air: the heap's top is as low either way
    assert tops[True] < 0.08 and abs(tops[True] - tops[False]) < 0.02, tops


def test_a_layered_drop_with_the_fall_simulated_does_not_climb():
    """With ``analytic_free_fall=False`` (the naive build) every layer starts ``drop_height`` above
    what has *landed*, not above the layers still falling, so the column streams down as it would
    analytically: 40 type-4 grains (5 layers) land no faster than a fall of about 0.1 m allows."""
    sim = CFG.replace(protocol=dataclasses.replace(CFG.protocol, analytic_free_fall=False))
    w = World(sim)
    pile = w.pile(0, "spiky", 6)
    params = PickParams(GrainSpec(4), grain_count=40, drop_height=0.1)
    r = w.pick(pile, params, seed=0)
    drop = next(ph for ph in r.health.phases if ph.phase == "drop")
    assert drop.ok, drop
    # a 0.1 m fall lands at 1.4 m/s; the column climbing 0.08 m a layer landed its top at 2.6 m/s
    assert drop.max_speed < 2.0, drop.max_speed


def test_impact_sub_steps_run_their_own_iterations_and_give_the_phase_its_own_back():
    """``SolverConfig.impact_iterations`` (a probe, not used by the presets: docs/performance.md)
    holds in the impact sub-steps of the drop only; the cached scene gets its iterations back."""
    cfg = CFG.replace(solver=dataclasses.replace(CFG.solver, impact_iterations=3, settle_iterations=9))
    w = World(cfg)
    pile, params = w.pile(0, "non-spiky", 3), PickParams(GrainSpec(4), grain_count=4)
    seen = set()

    def obs(phase, sc, d):
        seen.add((phase, sc.model.opt.timestep < cfg.solver.timestep, sc.model.opt.iterations))

    w.pick(pile, params, seed=0, observer=obs)
    assert ("drop", True, 3) in seen and ("drop", False, 9) in seen
    assert {it for ph, fine, it in seen if fine} == {3}
    assert w.scene(pile, params).model.opt.iterations == cfg.solver.iterations


def test_waiting_grains_collide_with_nothing_stay_put_and_get_their_contacts_back():
    """The layered drop's and the batched pour's holding pen: waiting grains are held still without
    contacts, a released grain falls and collides again, restore() gives every geom its contacts back."""
    from tangle_gym.world.protocol import _WaitingGrains

    sc = build_scene(CFG, [GrainSpec(1)] * 3)
    m, d = sc.model, mujoco.MjData(sc.model)
    contype, conaffinity = m.geom_contype.copy(), m.geom_conaffinity.copy()
    body_contype = m.body_contype.copy()
    for i, z in enumerate((0.02, 0.04, 0.06)):  # one above the other, on the container's axis
        d.qpos[sc.grain_qadr[i] + 2] = z
    mujoco.mj_forward(m, d)
    w = _WaitingGrains(sc, [1, 2])
    w.snapshot(d)
    geoms = [np.flatnonzero(m.geom_bodyid == b) for b in sc.grain_body]
    assert (m.geom_contype[geoms[0]] == contype[geoms[0]]).all()
    assert not m.geom_contype[np.concatenate(geoms[1:])].any()
    assert not m.geom_conaffinity[np.concatenate(geoms[1:])].any()
    assert not m.body_contype[sc.grain_body[1:]].any() and m.body_contype[sc.grain_body[0]]  # broad phase too
    q_wait = d.qpos[np.r_[sc.grain_qadr[1]:sc.grain_qadr[1] + 7, sc.grain_qadr[2]:sc.grain_qadr[2] + 7]].copy()
    for _ in range(200):
        w.hold(d)
        mujoco.mj_step(m, d)
    w.hold(d)
    assert d.qpos[sc.grain_qadr[0] + 2] < 0.01  # the released grain fell to the floor
    np.testing.assert_array_equal(
        d.qpos[np.r_[sc.grain_qadr[1]:sc.grain_qadr[1] + 7, sc.grain_qadr[2]:sc.grain_qadr[2] + 7]], q_wait)
    w.release([1])
    # placed as the drop places a released layer: a little above what landed before it (from its
    # 40 mm a 1 ms step without the protocol's impact sub-steps let it reach 1.49 of the 1.5 mm)
    d.qpos[sc.grain_qadr[1] + 2] = d.qpos[sc.grain_qadr[0] + 2] + 0.005
    w.snapshot(d)
    assert (m.geom_contype[geoms[1]] == contype[geoms[1]]).all()
    assert m.body_contype[sc.grain_body[1]] == body_contype[sc.grain_body[1]] and not m.body_contype[sc.grain_body[2]]
    g0, g1 = set(geoms[0].tolist()), set(geoms[1].tolist())
    touched, deepest = 0, 0.0  # steps with a contact between the two grains, and its deepest penetration
    for _ in range(400):
        w.hold(d)
        mujoco.mj_step(m, d)
        c = d.contact[: d.ncon]
        pair = [k for k in range(d.ncon) if {int(c.geom1[k]), int(c.geom2[k])} & g0 and {int(c.geom1[k]), int(c.geom2[k])} & g1]
        touched += bool(pair)
        deepest = max([deepest] + [-float(c.dist[k]) for k in pair])
    w.hold(d)
    z0, z1 = d.qpos[sc.grain_qadr[0] + 2], d.qpos[sc.grain_qadr[1] + 2]
    assert z1 > z0 + 0.5 * GrainSpec(1).thickness  # it landed on the first grain, not through it
    assert touched > 100 and deepest < 0.5 * GrainSpec(1).thickness, (touched, deepest)
    assert d.qpos[sc.grain_qadr[2] + 2] == 0.06
    w.restore()
    np.testing.assert_array_equal(m.geom_contype, contype)
    np.testing.assert_array_equal(m.geom_conaffinity, conaffinity)
    np.testing.assert_array_equal(m.body_contype, body_contype)
