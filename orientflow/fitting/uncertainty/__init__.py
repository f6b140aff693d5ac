"""How well a fit determines a law's parameters, and whether a richer law earns its keep.

* :mod:`~orientflow.fitting.uncertainty.local`: the local uncertainty after every fit
  (Jacobian of the residuals, flat directions, sandwich covariance, standard errors).
* :mod:`~orientflow.fitting.uncertainty.refits`: the global checks, independent refits
  through an executor: :func:`profile` (the objective minimised over the other parameters on
  a grid of one, recorded as a :mod:`~orientflow.fitting.uncertainty.profiles` ``Profile``) and
  :func:`parametric_bootstrap` (refits on replicates of the measurement noise made by
  :mod:`~orientflow.fitting.uncertainty.replicates`, recorded as a
  :mod:`~orientflow.fitting.uncertainty.bootstrap` ``Bootstrap``).
* :mod:`~orientflow.fitting.uncertainty.models`: laws fitted to the same scenes compared by an
  information criterion on the residuals.
* :mod:`~orientflow.fitting.uncertainty.twins`: scenes measured from a known law.

The per-node residuals they all use are :mod:`orientflow.fitting.residuals`.  This package
re-exports the public names for the layers above; the fitting modules themselves import the
submodules: the local uncertainty and the records a FitResult holds lie below the fit driver,
the refits above it.
"""

from orientflow.fitting.uncertainty.bootstrap import Bootstrap
from orientflow.fitting.uncertainty.local import LocalUncertainty, local_uncertainty, name_direction
from orientflow.fitting.uncertainty.models import (
    MODEL_COLUMNS,
    MODEL_NOTE,
    model_entry,
    model_rows,
    models_markdown,
)
from orientflow.fitting.uncertainty.profiles import Profile
from orientflow.fitting.uncertainty.refits import RefitSpec, parametric_bootstrap, profile, refit
from orientflow.fitting.uncertainty.replicates import model_Q, noise_sigma, replicate_scenes
from orientflow.fitting.uncertainty.twins import twin_scenes

__all__ = ["MODEL_COLUMNS", "MODEL_NOTE", "Bootstrap", "LocalUncertainty", "Profile",
           "RefitSpec", "local_uncertainty", "model_Q", "model_entry", "model_rows",
           "models_markdown", "name_direction", "noise_sigma", "parametric_bootstrap",
           "profile", "refit", "replicate_scenes", "twin_scenes"]
