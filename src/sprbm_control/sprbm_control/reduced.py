"""The closed-loop system's dynamics in the independent coordinates, from a (nominal) model:
Eq. (46)'s M_theta10 and F_t,theta1 (what the centralized controllers and the DFT's schedule use)."""
from __future__ import annotations

import numpy as np

from sprbm_sim.data import Data
from sprbm_sim.plant import reduced_terms_kernel


class ReducedModel:
    """M_theta10 and F_t,theta1 of Eq. (46): the closed-loop system's dynamics in the independent
    coordinates, from the nominal model: G^T M G, G^T (F_t + M c) (one compiled call)."""

    def __init__(self, model_nominal):
        self.model = model_nominal
        self.data = Data(model_nominal)

    def terms(self, q, v):
        from sprbm_sim.plant import ST_OK
        m, d = self.model, self.data.ws
        st = reduced_terms_kernel(m.kd, self.data.support, m.independent_v, m.dependent_v,
                                  np.ascontiguousarray(q, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64), d)
        if st != ST_OK:
            raise ValueError(f"the nominal model's reduced dynamics failed at this state (status {st})")
        return d.Mr.copy(), d.F.copy(), d.G.copy()
