"""The meter's model: design → tube FE (Eq 1–4) → modal reduction (Eq 5–6) → state space (Eq 10)."""

from vmeter.model.cache import cached_model
from vmeter.model.design import Design, default_design, load_design, loads_design
from vmeter.model.modal import ModeInfo, ReducedModel, StateSpace, build_model

__all__ = [
    "Design", "default_design", "load_design", "loads_design",
    "ModeInfo", "ReducedModel", "StateSpace", "build_model", "cached_model",
]
