"""ti-tendon: quasi-static tendon networks on Taichi kernels (units: mm, N, MPa)."""
from .builder import ModelBuilder
from .model import Model, ModelError
from .solver import State, solve, expand_positions
from .results import Result

__version__ = "0.1.0"


def load(path) -> Model:
    """Read a model file (TOML, see README) into a `Model`, or a bundled model
    by name from any folder (``load("v_pair")``, ``load("wrap")``); raises
    `ModelError` (one line naming the file and the entry)."""
    from .model_file import load_model
    return load_model(path)


__all__ = ["Model", "ModelBuilder", "ModelError", "State", "Result", "solve", "load",
           "expand_positions"]
