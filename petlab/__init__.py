"""petlab: reproduction package for Garcia, Cao & Casbeer, "Periodic Event-Triggered
Synchronization of Linear Multi-agent Systems with Communication Delays".

The public API is flat: ``petlab.Graph``, ``petlab.MultiAgentSystem``, ``petlab.simulate``,
``petlab.load_paper_example`` …; every function that implements a formula names the
paper's equation label in its docstring.
"""

__version__ = "0.1.0"

from ._validate import *  # noqa: F401,F403
from ._validate import __all__ as _v
from .bounds import *  # noqa: F401,F403
from .bounds import __all__ as _bo
from .config import *  # noqa: F401,F403
from .config import __all__ as _cf
from .consensus import *  # noqa: F401,F403
from .consensus import __all__ as _co
from .delays import *  # noqa: F401,F403
from .delays import __all__ as _de
from .design import *  # noqa: F401,F403
from .design import __all__ as _ds
from .graph import *  # noqa: F401,F403
from .graph import __all__ as _gr
from .paths import *  # noqa: F401,F403
from .paths import __all__ as _pa
from .simulate import *  # noqa: F401,F403
from .simulate import __all__ as _si
from .strategies import *  # noqa: F401,F403
from .strategies import __all__ as _st
from .system import *  # noqa: F401,F403
from .system import __all__ as _sy
from .results import EnsembleResult, SimulationResult  # noqa: E402
from .report import build_report, write_report  # noqa: E402
from .sweep import load_grid, read_table, run_sweep  # noqa: E402

# petlab.plotting (matplotlib), petlab.io, petlab.bench and petlab.pipeline stay submodules.
__all__ = ["__version__", *_v, *_bo, *_cf, *_co, *_de, *_ds, *_gr, *_pa, *_si, *_st, *_sy,
           "EnsembleResult", "SimulationResult", "build_report", "write_report", "load_grid", "read_table", "run_sweep"]
