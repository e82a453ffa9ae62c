"""Event-driven engine (Numba kernel + thin driver). Imports without JAX."""
from .driver import (CollapseError, CollapsePoint, Engine, EngineError, SampleBlock, copy_state, new_state,
                     state_from_arrays)
from .kernel import State

__all__ = ["Engine", "EngineError", "CollapseError", "CollapsePoint", "SampleBlock", "State", "new_state", "copy_state",
           "state_from_arrays"]
