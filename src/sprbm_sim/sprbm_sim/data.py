"""Pinocchio's Data for the SPRBM: everything the algorithms write, made by the caller.

    model = sprbm_sim.load_model()       # immutable: topology, placements, inertias (model.py)
    data = model.create_data()           # once per run: the arrays every algorithm works in

A Data holds the evaluation workspace (`ws`, plant.PlantData: kinematics, closure, dynamics,
RK4), the model's kernel arrays (`kd`, the model's own), the support matrix of the tree, the
motor map of Eq. (5) (with them `pm`, the plant.PlantModel the kernels take) and the
subsystems' sensor layout (sensors.SensorLayout). Nothing
in the packages keeps a Data or a model behind the caller's back: a run makes its data, and both
go when the run does.
"""
from __future__ import annotations


class Data:
    """The workspace of one model (module docstring); model.create_data() makes one."""

    def __init__(self, model):
        from .kinematics import support_matrix
        from .plant import PlantModel, make_data, motor_map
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
            from .sensors import SensorLayout
            self._layout = SensorLayout(self._model)
        return self._layout
