"""Coding: the scheme contract, the paper's hypercube scheme, the modal scheme, the wire
format and the encoder / decoder endpoints (the registry of schemes by name is
:mod:`bitrate_etc.schemes`).

The names below load at their first use, as the top-level package's do: importing one
module of the package (``coding.base``, ``coding.quantizer``) runs this ``__init__``, and
the endpoints, which sit above the design record, must not come with it. The function
``endpoints`` is not among them: ``bitrate_etc.coding.endpoints`` is its module, which a
lazy name of the same name would shadow only until the module is imported.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import attach

#: public name -> the module of this package that defines it
_EXPORTS: dict[str, str] = {
    "HEADER_BITS": "wire",
    "Allocation": "base",
    "BitRequest": "base",
    "CodingScheme": "base",
    "Decoder": "endpoints",
    "Encoded": "base",
    "Encoder": "endpoints",
    "HypercubeScheme": "hypercube",
    "NoAllocation": "base",
    "Packet": "wire",
    "SharedKnowledge": "endpoints",
    "pack_fields": "wire",
    "unpack_fields": "wire",
}

__getattr__, __dir__, __all__ = attach(__name__, _EXPORTS, globals())


# what type checkers see: the names below the design record (the endpoints' names, which
# sit above it, are typed where they are defined: ``bitrate_etc.coding.endpoints``)
if TYPE_CHECKING:
    from .base import Allocation as Allocation
    from .base import BitRequest as BitRequest
    from .base import CodingScheme as CodingScheme
    from .base import Encoded as Encoded
    from .base import NoAllocation as NoAllocation
    from .hypercube import HypercubeScheme as HypercubeScheme
    from .wire import HEADER_BITS as HEADER_BITS
    from .wire import Packet as Packet
    from .wire import pack_fields as pack_fields
    from .wire import unpack_fields as unpack_fields
