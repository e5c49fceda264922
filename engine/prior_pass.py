"""The classical prior of a prior model for H×W arrays (training, evaluation, torch inference),
rendered with the same GL pass the AO pass runs for such a model (:mod:`.prior` has the spec).
"""

from __future__ import annotations

import numpy as np

from .ao_pass import AmbientOcclusion
from .context import create_context
from .prior import resolve, with_defaults


class PriorRenderer:
    """The prior of a resolved spec for H×W arrays (training, evaluation, torch inference):
    the same GL pass the AO pass runs for a prior model."""

    def __init__(self, spec: dict, ctx=None):
        self.spec = resolve(spec)
        self._own = ctx is None
        self.ctx = ctx or create_context()
        st = with_defaults(self.spec)      # every field an AO pass setting
        self._ao = AmbientOcclusion(self.ctx, st.pop("method"), radius=1.0, **st)

    def render(self, depth: np.ndarray, normal: np.ndarray, camera, radius: float) -> np.ndarray:
        """H×W float32 prior for row-0-at-the-top arrays and world radius R."""
        self._ao.configure(radius=float(radius))
        return self._ao.render_arrays(depth, normal, camera)

    def release(self):
        self._ao.release()
        if self._own:
            self.ctx.release()
