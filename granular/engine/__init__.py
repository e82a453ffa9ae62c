"""Event-driven engine (Numba kernel + thin driver). Imports without JAX."""
from .driver import CollapseError, CollapsePoint, Engine, EngineError, SampleBlock, copy_state, new_state
from .kernel import State

__all__ = ["Engine", "EngineError", "CollapseError", "CollapsePoint", "SampleBlock", "State", "new_state", "copy_state"]
