"""Each controller's law against a hand computation of its equation at one state: the printed
Eqs. (40), (47), (49), (50) for the `*-paper` set and their alternative readings, and the fair
`cft`. The numbers are computed here with numpy from the equations' symbols (docs/control-design.md);
the model terms (M_theta10, F_t,theta1, and the recursion's I_q0, F_Tx, q_d''^rd) come from the
project's reduced model and recursion, which tests/test_dynamics.py and tests/test_recursion.py
check against Pinocchio and the constrained dynamics."""
import numpy as np
import pytest

import sprbm_sim as ss
from helpers import controller_step, step_input_of
from sprbm_control.reduced import ReducedModel
from sprbm_control.registry import make_controller
from sprbm_sim.topology import topology

K_ALPHA, NU, LAM, DELTA = 15.0, 0.8, 1e-3, 1e-3        # Section V / Eq. (47)
K_Z1 = np.array([1.2, 1.0, 1.0, 1.0, 1.0])
K_Z2 = 1e-4
K_P = np.array([30.0, 10, 10, 10, 30])                  # Eq. (50)
K_D = np.array([20.0, 6, 6, 6, 15])


def sig(x, p):
    return np.sign(x) * np.abs(x) ** p                  # Eq. (33)


def f_ds(x):
    return np.where(np.abs(x) >= LAM, np.abs(x), abs(DELTA))       # Eq. (43)


def bracket_printed(x1, x2, qdd):
    """Eq. (47)'s bracket: alpha_z' = -nu K_alpha f_ds(x1)^(nu-1) x1', z2 = x2 + K_alpha sig(x1)^nu."""
    alpha_dot = -NU * K_ALPHA * f_ds(x1) ** (NU - 1) * x2
    z2 = x2 + K_ALPHA * sig(x1, NU)
    return qdd + alpha_dot - x1 - K_Z1 * sig(z2, NU) - K_Z2 * np.sign(z2)


def bracket_eq32(x1, x2, qdd):
    """Eq. (40)'s bracket with Eq. (32)'s alpha_z = -K_a1 x1 - K_a2 sig(x1)^nu, K_a1 = K_a2 = 15."""
    alpha = -K_ALPHA * x1 - K_ALPHA * sig(x1, NU)
    alpha_dot = -K_ALPHA * x2 - K_ALPHA * NU * f_ds(x1) ** (NU - 1) * x2
    z2 = x2 - alpha                                     # Eq. (31)
    return qdd + alpha_dot - x1 - K_Z1 * sig(z2, NU) - K_Z2 * np.sign(z2)


@pytest.fixture(scope="module")
def state(model):
    """A state off the desired motion: the plant at 1.5 s of the trajectory, errors of either sign
    and size on both sides of lambda_sig, random speeds; the nominal model at 5/6 mass."""
    from sprbm_control.trajectory import DesiredTrajectory
    from sprbm_sim.scenario import Scenario
    rng = np.random.default_rng(21)
    traj = DesiredTrajectory(model, Scenario(duration=3.0))
    k = 1500
    plant = ss.Plant(model, traj.q[k], traj.v[k][model.independent_v] + 0.05 * rng.standard_normal(11))
    plant.u_M = 0.05 * rng.standard_normal(7)
    plant.evaluate()
    joints = topology(model).joints
    iq = [model.q_idx[model.body(j)] for j in joints]
    iv = [model.v_idx[model.body(j)] for j in joints]
    qd = plant.q.copy()
    qd[iq] += np.array([2e-3, -4e-4, 3e-2, -1e-2, 5e-3])      # x1 = q - qd
    des_j = np.stack([qd[iq], traj.v[k][iv], traj.a[k][iv]], axis=1)
    u_b = rng.standard_normal(6)
    inp = step_input_of(model, plant, k, qd, traj.v[k], traj.a[k], des_j, u_b)
    x1 = plant.q[iq] - qd[iq]
    x2 = plant.v[iv] - traj.v[k][iv]
    nominal = ss.load_model(scale=5 / 6)
    return dict(inp=inp, x1=x1, x2=x2, qdd=traj.a[k][iv], nominal=nominal, u_b=u_b,
                terms=ReducedModel(nominal).terms(plant.q, plant.v), iv=iv)


def test_the_state_exercises_both_branches_of_f_ds(state):
    assert np.any(np.abs(state["x1"]) < LAM) and np.any(np.abs(state["x1"]) >= LAM)
    assert np.all(np.abs(state["x2"]) > 1e-4)


def test_cft_paper_is_eq_47_as_printed(state):
    Mr, F, _ = state["terms"]
    u_hand = Mr[6:, 6:] @ bracket_printed(state["x1"], state["x2"], state["qdd"]) + F[6:]
    u = controller_step(make_controller("cft-paper", state["nominal"]), state["inp"]).u_I
    assert np.abs(u - u_hand).max() < 1e-12 * max(1.0, np.abs(u_hand).max())


def test_cft_paper_free_reads_m_theta10_as_the_free_floating_inertia(state):
    Mr, F, _ = state["terms"]
    Mbb, MbI, MIb, MII = Mr[:6, :6], Mr[:6, 6:], Mr[6:, :6], Mr[6:, 6:]
    M_free = MII - MIb @ np.linalg.solve(Mbb, MbI)
    F_free = F[6:] - MIb @ np.linalg.solve(Mbb, F[:6])
    u_hand = M_free @ bracket_printed(state["x1"], state["x2"], state["qdd"]) + F_free
    u = controller_step(make_controller("cft-paper-free", state["nominal"]), state["inp"]).u_I
    assert np.abs(u - u_hand).max() < 1e-10 * max(1.0, np.abs(u_hand).max())


def test_fair_cft_gives_the_commanded_accelerations_with_this_steps_bus_wrench(model, state):
    """`cft` with the nominal model equal to the plant: applied through Eq. (5) with u_b, its
    torques give the joints exactly the commanded accelerations of Eq. (32)'s bracket (the
    printed Eq. 47, which leaves the bus's recoil in d_theta1, does not)."""
    from sprbm_control.allocation import Allocator
    x1, x2, qdd, u_b = state["x1"], state["x2"], state["qdd"], state["u_b"]
    inp = state["inp"]
    a_cmd = bracket_eq32(x1, x2, qdd)
    plant = ss.Plant(model, inp.q, inp.v[model.independent_v])
    for name, exact in (("cft", True), ("cft-paper", False)):
        u_I = controller_step(make_controller(name, model), inp).u_I
        plant.u_M, plant.bus_wrench = Allocator(model).allocate(inp.q, u_I), u_b
        a = plant.evaluate()[6:]
        target = a_cmd if exact else bracket_printed(x1, x2, qdd)
        if exact:
            assert np.abs(a - target).max() < 1e-9 * np.abs(target).max()
        else:
            assert np.abs(a - target).max() > 1e-3 * np.abs(target).max()


@pytest.mark.parametrize("name, whole", [("dft-paper", False), ("dft-paper-whole", True)])
def test_dft_paper_is_eq_49_at_the_measured_state(state, name, whole):
    """u*_i = M_theta10,ii (bracket)_i + F*_i, F*_i the part of F_t,theta1,i due to joint i's own
    speed (dft-paper) or the whole entry (dft-paper-whole)."""
    Mr, F, G = state["terms"]
    inp = state["inp"]
    red = ReducedModel(state["nominal"])
    qI = inp.v[state["nominal"].independent_v]
    F_star = np.empty(5)
    for i in range(5):
        F_star[i] = F[6 + i] if whole else red.terms(inp.q, G[:, 6 + i] * qI[6 + i])[1][6 + i]
    u_hand = np.diag(Mr)[6:] * bracket_printed(state["x1"], state["x2"], state["qdd"]) + F_star
    u = controller_step(make_controller(name, state["nominal"]), inp).u_I
    assert np.abs(u - u_hand).max() < 1e-12 * max(1.0, np.abs(u_hand).max())
    if not whole:   # the two readings differ at this state
        assert np.abs(F_star - F[6:]).max() > 1e-6


@pytest.mark.parametrize("name", ["rft-paper", "rpd-paper", "rpd-paper-rd"])
def test_paper_recursive_laws_as_printed(state, name):
    """Eq. (40) u = I_q0 (bracket) + F_Tx + q_d''^rd; Eq. (50) u = F_Tx - K_P x1 - K_D x2 + q_d''
    with + I_q0 q_d'' (rpd-paper) or + q_d''^rd (rpd-paper-rd), at the recursion's own I_q0,
    F_Tx and q_d''^rd of each joint."""
    ctrl = make_controller(name, state["nominal"])
    u = controller_step(ctrl, state["inp"]).u_I
    x1, x2, qdd = state["x1"], state["x2"], state["qdd"]
    b = bracket_eq32(x1, x2, qdd)
    for i in range(5):
        I_q0, F_Tx, q_rd, _ = ctrl.terms[i]
        if name == "rft-paper":
            hand = I_q0 * b[i] + F_Tx + q_rd
        elif name == "rpd-paper":
            hand = F_Tx - K_P[i] * x1[i] - K_D[i] * x2[i] + I_q0 * qdd[i]
        else:
            hand = F_Tx - K_P[i] * x1[i] - K_D[i] * x2[i] + q_rd
        assert abs(u[i] - hand) < 1e-12 * max(1.0, abs(hand)), (i, u[i], hand)
    # the symbols are not trivial at this state (each term matters)
    q_rd = np.array([ctrl.terms[i][2] for i in range(5)])
    assert np.abs(q_rd).max() > 1e-6 and min(ctrl.terms[i][0] for i in range(5)) > 0
