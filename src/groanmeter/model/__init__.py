"""The paper's model: parameters, driveline reduction, matrices and modes, forcing, the spec.

:class:`ModelSpec` is a model to simulate as one value (parameters, effects,
forcing, solver settings), loaded from and written to parameter files.
"""

from groanmeter.model.parameters import ModelParams
from groanmeter.model.spec import ForcingSpec, ModelSpec

__all__ = ["ForcingSpec", "ModelParams", "ModelSpec"]
