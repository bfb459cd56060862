"""SLAMuZero / MuZero networks: config, observation, h/q/f/g, supports, search adapter.

See docs/model.md. Entry points::

    from shared.networks import ModelConfig, build_model, ObservationSpec, build_observation, collate
"""

from .config import ModelConfig, ObservationConfig, PluginConfig, SupportConfig
from .model import Heads, MuZeroModel, NetworkOutput, build_model, load_class, parameter_count
from .observation import ObservationSpec, build_observation, collate, resize_map
from .search_adapter import RootOutput, make_recurrent_fn, root_inference
from .support import Support

__all__ = [
    "Heads",
    "ModelConfig",
    "MuZeroModel",
    "NetworkOutput",
    "ObservationConfig",
    "ObservationSpec",
    "PluginConfig",
    "RootOutput",
    "Support",
    "SupportConfig",
    "build_model",
    "build_observation",
    "collate",
    "load_class",
    "make_recurrent_fn",
    "parameter_count",
    "resize_map",
    "root_inference",
]
