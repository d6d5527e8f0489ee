"""The amortized posterior of the asymmetry plane (docs/posterior.md): a population prior
(`prior`), the camera model and the waveform's summary features (`observe`), a mixture
density network run in numpy (`estimator`), and the answer for one waveform (`api`)."""

from .api import Posterior as Posterior
from .api import Region as Region
from .api import posterior as posterior
from .estimator import load_estimator as load_estimator
from .prior import load_prior as load_prior

__all__ = ["Posterior", "Region", "load_estimator", "load_prior", "posterior"]
