"""Old name of `ti_tendon.model_file` (the model file format), kept for users'
imports; atomic file writing is `ti_tendon.artifacts`."""
from .model_file import (EXTENSION_KEYS, bundled_models, load_model, model_from_dict,  # noqa: F401
                         model_path, model_to_toml)
