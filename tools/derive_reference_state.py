"""Derive the model file's reference_state: the threefold-symmetric "crown" configuration at
Table II's maximum extension 1, built from the Bricard's DH loop (docs/model.md, "Geometry").

Run: .venv/bin/python tools/derive_reference_state.py  (prints the YAML block to paste).
The Bricard's DH frames are built in its own frame; the loop is placed with its symmetry axis on
the base axis, its #12B joint at leg 1's azimuth and the three S centres counter-clockwise seen
from +z (bus outward); the leg angles theta_i2 follow from the S centres' radius.
"""
import sys

import numpy as np

sys.path.insert(0, "src/sprbm_sim")
import sprbm_sim as ss  # noqa: E402
from sprbm_sim.spatial import rot_to_quat  # noqa: E402


def Rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def Rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def H(R=np.eye(3), p=(0, 0, 0)):
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = p
    return M


def main():
    model = ss.load_model()
    a, r1, h1, l = 0.5, 0.1, 0.08, 0.5
    alpha = np.deg2rad([30, -30, 30, -30, 30, -30])
    th_dh = np.arccos(np.cos(np.pi / 6) / (1 + np.cos(np.pi / 6)))   # theta_A = theta_C (crown)
    theta_12B = np.pi - th_dh
    F = [np.eye(4)]
    for k in range(6):
        F.append(F[-1] @ H(Rz(th_dh)) @ H(p=(a, 0, 0)) @ H(Rx(alpha[k])))
    assert np.abs(F[6] - np.eye(4)).max() < 1e-12
    S = np.array([F[0][:3, 3], F[2][:3, 3], F[4][:3, 3]])
    c = S.mean(0)
    n = np.cross(S[1] - S[0], S[2] - S[0])
    n /= np.linalg.norm(n)
    x = S[0] - c
    rho = np.linalg.norm(x)
    x /= rho
    RB = np.array([x, np.cross(n, x), n])           # Bricard coordinates -> base coordinates
    theta_i1 = model.states["max_extension_1"]["11"]
    E = np.array([r1 + l * np.cos(theta_i1), h1 + l * np.sin(theta_i1)])
    zS = E[1] + np.sqrt(l ** 2 - (rho - E[0]) ** 2)
    phi2 = np.arctan2(zS - E[1], rho - E[0])
    theta_i2 = np.mod(phi2 - theta_i1 - np.pi, 2 * np.pi)
    q = ss.neutral_configuration(model)
    for leg in "123":
        ss.set_joint(model, q, leg + "1", theta_i1)
        ss.set_joint(model, q, leg + "2", theta_i2)
        ss.set_joint(model, q, leg + "2B" if leg != "1" else "12B", theta_12B)
    ss.set_joint(model, q, "12B", theta_12B)
    R, p, _ = ss.kinematics(model, q)
    base_R, base_p = R[model.body("1")], p[model.body("1")]
    out = {}
    for leg, k in zip("123", (0, 2, 4)):
        R_iA = base_R @ RB @ F[k][:3, :3]
        R_i2 = R[model.body(leg + "2")]
        Q = rot_to_quat(R_i2.T @ R_iA)
        ss.set_joint(model, q, leg + "2A", Q)
        out[leg + "2A"] = Q
        # the S centre from the legs equals the Bricard's #iB point
        S_base = RB @ (F[k][:3, 3] - c) + np.array([0, 0, zS])
        S_leg = base_R.T @ (p[model.body(leg + "2A")] - base_p)
        assert np.allclose(S_base, S_leg, atol=1e-12), (S_base, S_leg)
    res = np.abs(ss.closure_residual(model, q)).max()
    print(f"# crown: theta_12B = {theta_12B:.12f}, theta_i2 = {theta_i2:.12f}, rho = {rho:.6f}, "
          f"closure residual {res:.2e}")
    print("reference_state:")
    print(f'  "1": 0.0')
    for leg in "123":
        print(f'  "{leg}1": {float(theta_i1)!r}')
        print(f'  "{leg}2": {float(theta_i2)!r}')
    for leg in "123":
        print(f'  {leg}2A: [{", ".join(repr(float(x)) for x in out[leg + "2A"])}]')
    for leg in "123":
        print(f'  {leg}2B: {float(theta_12B)!r}')


if __name__ == "__main__":
    main()
