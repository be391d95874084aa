"""gs_core: the pure, fixed-step gain-scheduled controller core of the thesis.

Runtime (numpy only): :class:`Params`, :class:`Config`, :mod:`model`, :class:`GainTable`,
:mod:`schedule`, :class:`Controller`, :mod:`reference`. Design-time (scipy, python-control):
:mod:`gs_core.design`, imported explicitly, never by the runtime path.
"""
from .config import Config, DesignConfig, Limits, ObserverConfig, ScheduleConfig
from .controller import Controller
from .params import Params
from .table import GainTable

__all__ = ["Config", "DesignConfig", "Limits", "ObserverConfig", "ScheduleConfig",
           "Controller", "Params", "GainTable"]
__version__ = "0.1.0"
