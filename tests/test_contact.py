"""Contact between the links and a free-floating target (sprbm_sim.contact): the geometry, the
law's power balance, momentum and energy through an impact, the capture file's checks."""
import numpy as np
import pytest

import sprbm_sim as ss
from sprbm_sim import contact as ct
from sprbm_sim.kinematics import integrate_config


def _scene(model, q, **law):
    """The robot at rest at q and the default capture file's target, moving onto a link."""
    target, base = ct.load_capture()
    return ct.CaptureScene(model, q, target, base._replace(**law))


@pytest.fixture(scope="module")
def ext2(model):
    return ss.table2_state(model, "max_extension_2")


def test_closest_points_of_two_segments():
    rng = np.random.default_rng(3)
    grid = np.linspace(0.0, 1.0, 401)
    for _ in range(40):
        p1, q1, p2, q2 = rng.standard_normal((4, 3))
        if _ % 10 == 0:                            # parallel segments, and a point-like one
            q2 = p2 + (q1 - p1) * rng.uniform(-2, 2)
        s, t = ct.closest_points(p1, q1, p2, q2)
        assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0
        best = np.linalg.norm(p1 + s * (q1 - p1) - p2 - t * (q2 - p2))
        # brute force over a grid of both parameters
        A = p1 + grid[:, None] * (q1 - p1)
        B = p2 + grid[:, None] * (q2 - p2)
        brute = np.sqrt(((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)).min()
        assert best <= brute + 1e-12
        assert best >= brute - 1e-2 * np.linalg.norm(q1 - p1 + q2 - p2)     # the grid's resolution


def test_the_default_target_starts_apart_and_reaches_a_link(model, ext2):
    scene = _scene(model, ext2)
    assert scene.gap() > 0.0
    touched = 0.0
    for _ in range(400):
        scene.step(1e-3)
        touched = max(touched, float(scene.cd.depth.max()))
    assert touched > 1e-4                        # the impact happened within 0.4 s


def test_generalized_contact_force_does_the_links_work(model, ext2):
    """tau_c . v equals the power of the force on the link at its material point, whose velocity
    is taken here from the model's kinematics by finite differences (not the Jacobian columns)."""
    scene = _scene(model, ext2)
    while scene.n_contacts == 0:
        scene.step(1e-3)
    for _ in range(5):
        scene.step(1e-3)
    p, cd = scene.plant, scene.cd
    R, pos, _ = ss.kinematics(model, p.q)
    h = 1e-7                                     # central differences along v
    moved = []
    for sign in (1.0, -1.0):
        qh = np.empty_like(p.q)
        integrate_config(model.kd, p.q, sign * h * p.v, qh)
        moved.append(ss.kinematics(model, qh)[:2])
    power = 0.0
    touching = np.flatnonzero(cd.depth > 0)
    for j in touching:                           # every pair in contact (two links meet at a joint)
        i, P = scene.cm.body[j], cd.point[j]
        local = R[i].T @ (P - pos[i])
        ends = [ph[i] + Rh[i] @ local for Rh, ph in moved]
        power -= cd.force[j] @ (ends[0] - ends[1]) / (2 * h)
    assert len(touching) >= 1 and np.linalg.norm(cd.force[touching]) > 1e-3
    assert abs(cd.tau_c @ p.v - power) < 1e-5 * abs(power)


def test_momentum_is_conserved_through_an_impact(model, ext2):
    scene = _scene(model, ext2, damping=0.0)         # friction on: it is internal too
    m0, t0 = scene.momentum(), scene.target_momentum()
    steps = 0
    while scene.n_contacts == 0 and steps < 600:
        scene.step(1e-3)
        steps += 1
    for _ in range(300):
        scene.step(1e-3)
    m1 = scene.momentum()
    moved = np.abs(scene.target_momentum() - t0)
    assert moved.max() > 1e-2 * np.abs(m0).max()      # the target's momentum changed: it hit
    assert np.abs(m1 - m0).max() / np.abs(m0).max() < 1e-9


def test_energy_holds_without_damping_and_falls_with_it(model, ext2):
    elastic = _scene(model, ext2, damping=0.0, friction=0.0)
    damped = _scene(model, ext2, damping=0.5, friction=0.3)
    E0 = elastic.energy()
    Ee, Ed = [], []
    for _ in range(700):
        elastic.step(1e-3)
        damped.step(1e-3)
        Ee.append(elastic.energy())
        Ed.append(damped.energy())
    Ee, Ed = np.array(Ee), np.array(Ed)
    assert np.abs(Ee - E0).max() / E0 < 1e-7
    assert np.all(np.diff(Ed) <= 1e-10 * E0)
    assert Ed[-1] < 0.999 * E0                         # the damped impact lost energy


def test_a_target_overlapping_the_robot_is_refused(model, ext2):
    target, law = ct.load_capture()
    scene = ct.CaptureScene(model, ext2, target, law)
    i = scene.cm.body[0]
    R, p, _ = ss.kinematics(model, ext2)
    inside = p[i] + R[i] @ (0.5 * (scene.cm.a[0] + scene.cm.b[0]))
    with pytest.raises(ValueError, match="target: overlaps"):
        ct.CaptureScene(model, ext2, target._replace(position=inside), law)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["target"].update(mass=-1), "target.mass: must be positive"),
    (lambda d: d["target"].pop("radius"), "target.radius: missing"),
    (lambda d: d["target"].update(position=[0, 1]), "target.position: expected 3 numbers"),
    (lambda d: d["target"].update(quaternion=[1, 1, 0, 0]), "target.quaternion: not a unit quaternion"),
    (lambda d: d["contact"].update(substeps=0.5), "contact.substeps: expected a whole number"),
    (lambda d: d["contact"].update(stifness=1), "contact.stifness: unknown key"),
    (lambda d: d.update(extra={}), "extra: unknown section"),
])
def test_bad_capture_files_name_the_key(edit, message):
    import yaml
    with open(ct.DEFAULT_CAPTURE) as fh:
        raw = yaml.safe_load(fh)
    raw.setdefault("contact", {})
    edit(raw)
    with pytest.raises(ValueError, match=message) as err:
        ct.load_capture(raw)
    assert "\n" not in str(err.value)


def _effective_inverse_mass(scene, j):
    """A = n^T (J_P G Mr^-1 G^T J_P^T + the target's mobility) n at capsule j's contact: the
    inverse of the pair's effective mass along the normal, the robot's through its closed loops
    (the plant's reduced Mr and G)."""
    from sprbm_sim.spatial import quat_to_rot
    p, cd, cm = scene.plant, scene.cd, scene.cm
    ws, i, P = p.ws, cm.body[j], cd.point[j]
    n = cd.force[j] / np.linalg.norm(cd.force[j])
    sup = p.data.support[i]
    JP = np.array([ws.L[k] + np.cross(ws.W[k], P) if sup[k] else np.zeros(3) for k in range(len(sup))]).T
    JPG = JP @ ws.G
    A_robot = n @ JPG @ np.linalg.solve(ws.Mr, JPG.T @ n)
    Rt = quat_to_rot(scene.y[ct.Y_Q:ct.Y_Q + 4])
    rn = np.cross(P - scene.y[ct.Y_P:ct.Y_P + 3], n)
    return A_robot + 1.0 / cm.mass + rn @ Rt @ cm.J_inv @ Rt.T @ rn


def test_an_impact_agrees_with_mujoco(model, ext2):
    """The same scene in MuJoCo (mjcf.to_mjcf with a CaptureExport: the target a free body,
    capsule pairs): a linear, undamped, frictionless contact (n = 1, c = 0, mu = 0) whose
    MuJoCo stiffness per unit mass is ours over the pair's effective mass at the onset. The
    onset within one 1 ms step; the target's momentum change (linear, and angular about its
    centre) after the impact within 2 % (the issue asks 10 %)."""
    mujoco = pytest.importorskip("mujoco")
    from sprbm_sim.mjcf import CaptureExport, to_mjcf, velocity_map
    K = 2000.0
    scene = _scene(model, ext2, stiffness=K, exponent=1.0, damping=0.0, friction=0.0)
    q0, y0 = scene.plant.q.copy(), scene.y.copy()
    ours_onset = None
    for k in range(400):
        scene.step(1e-3)
        if ours_onset is None and scene.n_contacts:
            ours_onset = scene.t
            A = _effective_inverse_mass(scene, int(np.argmax(scene.cd.depth)))
    assert ours_onset is not None and scene.n_contacts == 0    # it hit and came off
    dt = 1e-4
    xml = to_mjcf(model, dt, capture=CaptureExport(scene.cm, y0, stiffness=K * A))
    mm = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(mm)
    T, qperm = velocity_map(model, q0)
    nq, nv = model.nq, model.nv
    d.qpos[:nq] = q0[qperm]
    d.qpos[nq:] = y0[:7]
    d.qvel[:nv] = 0.0
    d.qvel[nv:] = y0[7:]
    mj_onset = None
    for k in range(int(round(scene.t / dt))):
        mujoco.mj_step(mm, d)
        if mj_onset is None and any(d.contact[c].dist < 0 for c in range(d.ncon)):
            mj_onset = d.time
    assert mj_onset is not None and abs(mj_onset - ours_onset) <= 1e-3
    # the target's momentum change: linear, and angular about its centre (inertial)
    from sprbm_sim.spatial import quat_to_rot
    def momenta(p, Q, v, w):
        return np.concatenate([scene.cm.mass * v, quat_to_rot(Q) @ scene.cm.J @ w])
    start = momenta(y0[0:3], y0[3:7], y0[7:10], y0[10:13])
    ours = momenta(scene.y[0:3], scene.y[3:7], scene.y[7:10], scene.y[10:13]) - start
    mj = momenta(d.qpos[nq:nq + 3], d.qpos[nq + 3:nq + 7], d.qvel[nv:nv + 3], d.qvel[nv + 3:nv + 6]) - start
    assert np.linalg.norm(ours[:3]) > 0.1 * np.linalg.norm(start[:3])      # the impact took momentum
    assert np.linalg.norm(mj[:3] - ours[:3]) <= 0.02 * np.linalg.norm(ours[:3])     # issue: 10 %; measured 0.8 %
    assert np.linalg.norm(mj[3:] - ours[3:]) <= 0.02 * np.linalg.norm(ours[3:])


def test_the_clamp_closes_the_loop_onto_the_target_at_three_points(model, ext2):
    """Fig. 6's fourth state from the target's size: the Bricard's passive joint turned from
    maximum extension 2 until the loop holds the target, whose axis lies along the net port's;
    there at least three loop capsules touch it (to 0.1 mm) and none overlaps it."""
    target, law = ct.load_capture()
    cm = ct.contact_model(model, target, law)
    clamp = ct.clamp_state(model, ext2, cm)
    i = model.body(clamp.joint)
    assert clamp.joint in model.independent and clamp.joint not in model.motors     # the passive joint
    assert abs(clamp.angle - ext2[model.q_idx[i]]) > 0.05                # the loop moved
    assert abs(clamp.gap) < 1e-5
    assert np.abs(ss.closure_residual(model, clamp.q)).max() < 1e-10
    # the target at the clamp (contact.place, as stage 3 puts it): its surface distances to the loop's
    at_clamp = target._replace(placement="clamp", position=np.zeros(3), quaternion=np.array([1.0, 0, 0, 0]),
                               velocity=np.zeros(3), angular_velocity=np.zeros(3))
    placed = ct.place(at_clamp, clamp)
    assert np.allclose(placed.position, clamp.position, atol=1e-15)
    from sprbm_sim.spatial import quat_to_rot
    assert np.allclose(quat_to_rot(placed.quaternion)[:, 2], clamp.axis, atol=1e-12)     # its axis the port's
    offset = ct.place(at_clamp._replace(position=np.array([0.01, -0.02, 0.03])), clamp)
    d = offset.position - clamp.position
    assert np.isclose(d @ clamp.axis, 0.03) and np.isclose(np.linalg.norm(d), np.linalg.norm([0.01, 0.02, 0.03]))
    with pytest.raises(ValueError, match="placement clamp: place it first"):
        ct.CaptureScene(model, clamp.q, at_clamp, law)
    scene = ct.CaptureScene(model, clamp.q, placed._replace(radius=placed.radius - 2e-4), law)
    gaps = -scene.cd.depth - 2e-4
    loop = {int(b) for b in np.concatenate([model.cut_a, model.cut_b])}
    in_loop = np.array([b in loop for b in scene.cm.body])
    assert gaps[in_loop].min() > -1e-5
    assert np.sum(gaps[in_loop] < 1e-4) >= 3


def test_a_target_too_wide_for_the_port_is_refused(model, ext2):
    target, law = ct.load_capture()
    cm = ct.contact_model(model, target._replace(radius=0.3), law)
    with pytest.raises(ValueError, match="does not pass through the open net port"):
        ct.clamp_state(model, ext2, cm)
