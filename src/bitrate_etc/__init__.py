"""bitrate-etc: event-triggered control of linear systems under bounded bit rates.

An implementation of P. Tallapragada and J. Cortés, "Event-Triggered Stabilization of
Linear Systems Under Bounded Bit Rates" (IEEE TAC), with real bitstreams, exact
simulation, and the paper's Section VI reproduced.

The names below are loaded at their first use (the lazy loading of scientific Python's
SPEC 1): ``import bitrate_etc`` reads no numerical module, and ``bitrate_etc.simulate``
imports the loop, the design and numpy/scipy then. Subpackages (``bitrate_etc.sweep``,
``bitrate_etc.network``, ...) load the same way.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._lazy import attach
from ._version import __version__ as __version__

#: public name -> the module that defines it
_EXPORTS: dict[str, str] = {
    "BitContext": "policies",
    "BitrateEtcError": "errors",
    "ConstantDelay": "channel",
    "Design": "design",
    "Experiment": "experiment",
    "GuaranteeViolated": "errors",
    "InfeasibleDesign": "errors",
    "Instantaneous": "channel",
    "InvalidExperiment": "errors",
    "InvalidPolicy": "errors",
    "Plant": "plant",
    "RateLimited": "channel",
    "SimulationResult": "result",
    "build_design": "build",
    "design_from_experiment": "build",
    "compare": "comparison",
    "design_periodic": "timetriggered",
    "load_experiment": "experiment",
    "loads_experiment": "experiment",
    "modal_design": "coding.modal",
    "simulate": "loop",
    "simulate_periodic": "timetriggered",
}

__getattr__, __dir__, _names = attach(__name__, _EXPORTS, globals())
__all__ = ["__version__", *_names]


if TYPE_CHECKING:  # what type checkers and IDEs see: the same names, imported eagerly
    from .build import build_design as build_design
    from .build import design_from_experiment as design_from_experiment
    from .channel import ConstantDelay as ConstantDelay
    from .channel import Instantaneous as Instantaneous
    from .channel import RateLimited as RateLimited
    from .coding.modal import modal_design as modal_design
    from .comparison import compare as compare
    from .design import Design as Design
    from .errors import BitrateEtcError as BitrateEtcError
    from .errors import GuaranteeViolated as GuaranteeViolated
    from .errors import InfeasibleDesign as InfeasibleDesign
    from .errors import InvalidExperiment as InvalidExperiment
    from .errors import InvalidPolicy as InvalidPolicy
    from .experiment import Experiment as Experiment
    from .experiment import load_experiment as load_experiment
    from .experiment import loads_experiment as loads_experiment
    from .loop import simulate as simulate
    from .plant import Plant as Plant
    from .policies import BitContext as BitContext
    from .result import SimulationResult as SimulationResult
    from .timetriggered import design_periodic as design_periodic
    from .timetriggered import simulate_periodic as simulate_periodic
