"""Pinocchio's Data for the SPRBM: everything the algorithms write, made by the caller.

    model = sprbm_sim.load_model()       # immutable: topology, placements, inertias (model.py)
    data = sprbm_sim.Data(model)         # once per run: the arrays every algorithm works in

A Data holds the evaluation workspace (`ws`, PlantData: kinematics, closure, dynamics, RK4), the
model's kernel arrays (`kd`, the model's own), the support matrix of the tree, the motor map of
Eq. (5) (with them `pm`, the PlantModel the kernels take) and the subsystems' sensor layout
(sensors.SensorLayout). Nothing in the packages keeps a Data or a model behind the caller's
back: a run makes its data, and both go when the run does.
"""
from __future__ import annotations

from collections import namedtuple
from typing import NamedTuple

import numpy as np

from .closure import S3_ROWS
from .kinematics import support_matrix
from .model import KernelData
from .sensors import SensorLayout


# Pinocchio's Data: every array an evaluation writes, preallocated once per plant. A namedtuple,
# so that the compiled kernels read the fields by name (d.M, d.G) and Python sees the same arrays.
DATA_FIELDS = ("R", "p", "Rrel", "X", "W", "L", "J", "e", "J_axis", "G", "V", "V_t", "gam", "M", "h",
               "f_ext", "v", "vdot", "qdot", "tau",
               # closure: dependent block, its normal matrix and Cholesky factor, Newton scratch
               "JDT", "N", "LN", "qn", "dv", "dx", "tmp", "col", "sv", "sy", "warm",
               # reduced dynamics in the independent coordinates and its factor
               "trivial", "GT", "MGT", "Mr", "LM", "F", "c", "aI", "rhs",
               # RK4; the state the workspace was last evaluated at (stage 0's reuse checks it)
               "q0", "v0", "qs", "vs", "kq", "kv", "q_eval", "v_eval",
               # scratch of the kernels, which allocate nothing (borrow=True, _jit.njit)
               "s3", "Ic", "fb", "LC", "rb", "vr", "bs", "lam")
PlantData = namedtuple("PlantData", DATA_FIELDS)


def make_data(model):
    """Preallocated arrays for the kernels (Pinocchio's Data)."""
    nb, nv, nc, nq = model.nb, model.nv, model.nc, model.nq
    nI = len(model.independent_v)
    nd = nv - nI
    sv = np.ones(nd) / np.sqrt(nd)
    shapes = dict(
        R=(nb, 3, 3), p=(nb, 3), Rrel=(nb, 3, 3), X=(nb, 6, 6), W=(nv, 3), L=(nv, 3), J=(5 * nc, nv), e=5 * nc,
        J_axis=(nc, nv), G=(nv, nI), V=(nb, 6), V_t=(nb, 6), gam=5 * nc, M=(nv, nv), h=nv, f_ext=(nb, 6), v=nv,
        vdot=nv, qdot=nq, tau=nv, JDT=(nd, 5 * nc), N=(nd, nd), LN=(nd, nd), qn=nq, dv=nv, dx=nd, tmp=nd, col=nd,
        sv=nd, sy=nd, warm=1, trivial=nI, GT=(nI, nv), MGT=(nI, nv), Mr=(nI, nI), LM=(nI, nI), F=nI, c=nv, aI=nI, rhs=nI, q0=nq, v0=nI,
        qs=nq, vs=nI, kq=(4, nq), kv=(4, nI), q_eval=nq, v_eval=nI,
        s3=(S3_ROWS, 3), Ic=(nb + 3, 6, 6), fb=(nb + 3, 6), LC=(nI - 6, nI - 6), rb=nI, vr=nI, bs=nv, lam=5 * nc)
    arrays = {k: np.zeros(shapes[k]) for k in DATA_FIELDS}
    arrays["sv"][:] = sv
    return PlantData(**arrays)


def motor_map(model):
    """For each motor of u_M: (velocity index, -1) for a tree joint, (-1, cut index) for a cut."""
    mv, mc = [], []
    for name in model.motors:
        if name in model.cut_names:
            mv.append(-1)
            mc.append(model.cut_names.index(name))
        else:
            i = model.body(name)
            if model.nv_of(i) != 1:
                raise ValueError(f"motor at {name!r}: only single-axis joints can carry motors")
            mv.append(int(model.v_idx[i]))
            mc.append(-1)
    return np.array(mv, dtype=np.int64), np.array(mc, dtype=np.int64)


class PlantModel(NamedTuple):
    """The model's side of an evaluation (Data.pm): the tree, the closure's partition of Eqs. (3)-(4),
    the motors of Eq. (5)."""
    kd: KernelData
    support: np.ndarray         # (nb, nv) kinematics.support_matrix
    ind: np.ndarray             # the independent speeds q_I (Model.independent_v)
    dep: np.ndarray             # the dependent ones (Model.dependent_v)
    motor_v: np.ndarray         # motor_map: each motor's speed (tree joint) or -1
    motor_c: np.ndarray         # ... or its cut joint, else -1


class Data:
    """The workspace of one model (module docstring): Data(model) makes one."""

    def __init__(self, model):
        self.kd = model.kd
        self.support = support_matrix(model)
        self.motor_v, self.motor_c = motor_map(model)
        # the model's side of every evaluation, and the evaluation's arrays (plant.py)
        self.pm = PlantModel(self.kd, self.support, model.independent_v, model.dependent_v, self.motor_v, self.motor_c)
        self.ws = make_data(model)
        self._model = model
        self._layout = None

    @property
    def layout(self):
        """The subsystems' sensor layout (sensors.SensorLayout), built on first use."""
        if self._layout is None:
            self._layout = SensorLayout(self._model)
        return self._layout
