"""Coding: the quantizer (13), the wire format, and the encoder / decoder endpoints."""

from .endpoints import Decoder, Encoder, SharedKnowledge, endpoints
from .quantizer import HypercubeQuantizer, Quantizer
from .wire import HEADER_BITS, Packet, pack_fields, unpack_fields

__all__ = [
    "HEADER_BITS",
    "Decoder",
    "Encoder",
    "HypercubeQuantizer",
    "Packet",
    "Quantizer",
    "SharedKnowledge",
    "endpoints",
    "pack_fields",
    "unpack_fields",
]
