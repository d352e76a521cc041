"""What every serial chain shares (``serial_mdh``, ``urdf``): the tape of its frames (:mod:`.tape`),
closed-form derivatives and their code (:mod:`.derive`), the numeric helpers copied into the generated
code (:mod:`.helpers`) and local inverse kinematics (:mod:`.kinematics`)."""

from .derive import derive_chain, generate_chain_source
from .helpers import _HELPERS, _SERIES_U, _rotation_vector
from .kinematics import ChainKinematics

__all__ = ["derive_chain", "generate_chain_source", "ChainKinematics", "_HELPERS", "_SERIES_U",
           "_rotation_vector"]
