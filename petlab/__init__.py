"""petlab: reproduction package for Garcia, Cao & Casbeer, "Periodic Event-Triggered
Synchronization of Linear Multi-agent Systems with Communication Delays".

The public API is flat: ``petlab.Graph``, ``petlab.MultiAgentSystem``, ``petlab.simulate``,
``petlab.load_paper_example`` …, grouped below as in the documentation's API reference.  Two
methods keep their names in a namespace of their own: the paper's bounds (``petlab.bounds``:
``petlab.bounds.eta_condition_theorem3``, ``petlab.bounds.lambda_bar`` …) and the certificates
(``petlab.certificates``: the subpackage of the S-procedure method; its entry points
``petlab.certify`` and ``petlab.max_sigma`` are also here).
Every function that implements a formula names the paper's equation label in its docstring.

Importing :mod:`petlab` is cheap: each name is imported from its module on first use
(:pep:`562`), so python-control, cvxpy, matplotlib, dask and numba load only when a function
that needs them is called.  Plotting (:mod:`petlab.plotting`), result files
(:mod:`petlab.io`) and the command line (:mod:`petlab.cli`) stay submodules; the certificate method
is the subpackage :mod:`petlab.certificates`; the products that
``make`` builds (the report, the certificate tables, the atlas, the comparison, the pipeline) are
the subpackage :mod:`petlab.products`; validators (:mod:`petlab._validate`), paths
(:mod:`petlab.paths`) and tolerances stay importable from their modules.
"""

import importlib
import sys
import types

__version__ = "0.1.0"

#: The exported names, by group (the API reference follows this grouping), and the module of each.
_API_GROUPS: dict[str, dict[str, str]] = {
    "Systems": {
        "AgentDynamics": "system", "MultiAgentSystem": "consensus", "Theorem1Report": "consensus",
        "c2d_zoh": "system", "intersample_matrices": "system", "lyapunov_value": "consensus",
        "disagreement": "consensus", "simulate_continuous": "consensus", "ContinuousResult": "consensus",
    },
    "Graphs": {
        "Graph": "graph", "path_graph": "graph", "ring_graph": "graph", "ring_with_chords": "graph",
    },
    "Design": {
        "lmi_design": "design", "riccati_design": "design", "verify_lmi": "design", "max_alpha": "design",
        "lmi_matrix": "design", "feedback_gain": "design", "LMIResult": "design",
    },
    "Strategies": {
        "Strategy": "strategies", "Theorem2": "strategies", "Theorem3": "strategies",
        "Theorem3State": "strategies", "Periodic": "strategies", "ZOH": "strategies",
        "Continuous": "strategies", "STRATEGY_NAMES": "strategies", "get_strategy": "strategies",
        "register_strategy": "strategies", "with_dead_time": "strategies",
    },
    "Simulation and results": {
        "simulate": "simulate", "SimulationResult": "results", "Faults": "simulate",
        "simulate_batch": "simulate", "EnsembleResult": "results", "explore": "explore",
    },
    "Delays": {
        "DelayModel": "delays", "NoDelay": "delays", "FixedDelay": "delays", "RandomDelay": "delays",
        "TraceDelay": "delays", "make_delay_model": "delays",
    },
    "Bounds": {},
    "Certificates": {"certify": "certificates", "max_sigma": "certificates"},
    "Configuration": {
        "Config": "config", "load_config": "config", "load_paper_example": "config",
        "config_from_dict": "config", "run_config": "config",
    },
    "Sweeps and the report": {
        "run_sweep": "sweep", "load_grid": "sweep", "grid_from_dict": "sweep", "read_table": "sweep",
        "SweepGrid": "sweep", "SweepResult": "sweep", "build_report": "products.report",
        "write_report": "products.report",
    },
    "Errors": {
        "PetlabError": "_validate", "PetlabValueError": "_validate", "PetlabTypeError": "_validate",
        "NonFiniteStateError": "_validate",
    },
}

_MODULE_OF = {name: module for group in _API_GROUPS.values() for name, module in group.items()}

#: Groups whose names live in a namespace of their own (``petlab.bounds.eta_condition_theorem3``,
#: ``petlab.certificates.lifted_loop``): the module and its names documented on the group's page (None: its
#: whole ``__all__``).
_NAMESPACES: dict[str, tuple] = {
    "Bounds": ("bounds", (
        "E_matrix", "upsilon", "NormIntegral", "b_e", "lambda_bar", "V0", "V_M", "zbar_theorem2", "zbar_theorem3",
        "theorem3_constants", "Theorem3Constants", "upsilon_condition", "UpsilonCondition", "eta_condition_theorem2",
        "eta_condition_theorem3", "EtaCondition", "disagreement_bound", "V_envelope", "consensus_check",
        "consensus_check_result", "ConsensusCheck")),
    "Certificates": ("certificates", None),
}


def _namespace_names(group: str) -> tuple[str, list[str]]:
    """``(module, names)`` of a group's namespace (:data:`_NAMESPACES`), without the names ``petlab`` exports."""
    module, names = _NAMESPACES[group]
    if names is None:
        names = importlib.import_module(f".{module}", __name__).__all__
    return module, [n for n in names if n not in _MODULE_OF]

__all__ = ["__version__", *_MODULE_OF]


def _submodules() -> list[str]:
    """The public submodules (``petlab.plotting``, ``petlab.io``, ...), from the package folder."""
    import pkgutil

    return [m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")]


def __getattr__(name: str):
    """Import an exported name, or a submodule, on first access (:pep:`562`)."""
    if name in _MODULE_OF:
        value = getattr(importlib.import_module(f".{_MODULE_OF[name]}", __name__), name)
    elif not name.startswith("_") and name in _submodules():
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module 'petlab' has no attribute {name!r}")
    globals()[name] = value  # later accesses skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | set(_submodules()))


class _Package(types.ModuleType):
    """The package module, keeping ``petlab.simulate`` the function although a submodule has that name.

    Importing a submodule sets it as an attribute of its package; for :mod:`petlab.simulate` that
    would hide the function :func:`petlab.simulate`, so the import system's assignment is skipped
    (the module stays in ``sys.modules``, where ``from petlab.simulate import ...`` finds it).
    """

    def __setattr__(self, name, value):
        if name in _MODULE_OF and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
