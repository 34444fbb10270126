"""stickskid-ctrl: control design for piezoelectric stick-slip micropositioners.

The 2-DoF stick-skid microsystem of Rakotondrabe, Haddab and Lutz (ICRA 2005)
as documented in ``docs/model.md``: hybrid plant simulation, identification
of the layer's coefficients, stick-phase linearisation and closed-loop
positioning.

The package is layered; each layer imports only from the layers below it:

``model``
    parameters, piezo layer, LuGre friction, the plant's equations.
``sim``
    drives, the compiled integrator, :func:`simulate` and its results.
``analysis``
    stick-phase linearisation, stepping and reachability.
``ident``
    response records, experiments, fits.
``positioning``
    sensor, observer, fine-loop design, supervisor, closed-loop runs.

``plotting`` and ``cli`` sit on top; ``campaign`` (many runs on every core
or on a Dask cluster) is a leaf any layer may use. Every public name is
importable from the package itself.
"""

from . import _jit  # noqa: F401  (first: where numba caches the kernels, before any is defined)
from . import _compat
from .analysis import *  # noqa: F401,F403
from .analysis import __all__ as _analysis_all
from .campaign import __all__ as _campaign_all
from .campaign import available_cores, run_campaign  # noqa: F401
from .ident import *  # noqa: F401,F403
from .ident import __all__ as _ident_all
from .model import *  # noqa: F401,F403
from .model import __all__ as _model_all
from .positioning import *  # noqa: F401,F403
from .positioning import __all__ as _positioning_all
from .sim import *  # noqa: F401,F403
from .sim import __all__ as _sim_all

__all__ = [*_model_all, *_sim_all, *_analysis_all, *_ident_all, *_positioning_all, *_campaign_all]

__version__ = "0.1.0"

_compat.install(__name__)
