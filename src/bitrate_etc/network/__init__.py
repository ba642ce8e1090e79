"""The loop over a network: frames, the emulated channel, clocks, UDP transport.

The layers, from the wire up:

* :mod:`~bitrate_etc.network.frame` — the frame format (version, kind, sequence number,
  payload, optional truncated HMAC-SHA256 tag, CRC-32) and the replay window; pure.
* :mod:`~bitrate_etc.network.emulator` — the seeded channel between sensor and controller
  (rate limit, latency, loss, duplication, reordering, bit flips) and its log; pure.
* :mod:`~bitrate_etc.network.clock` — the virtual and the wall clock.
* :mod:`~bitrate_etc.network.udp` — asyncio UDP endpoints (only configured peers heard).
* :mod:`~bitrate_etc.network.keys` — the key file and the run's session id.
* :mod:`~bitrate_etc.network.link` — the processes' own messages, sealed and checked.
* :mod:`~bitrate_etc.network.errors` — the exceptions.

The frame format and the emulator are documented in docs/network.md.
"""

from .clock import Clock as Clock
from .clock import VirtualClock as VirtualClock
from .clock import WallClock as WallClock
from .emulator import ChannelConfig as ChannelConfig
from .emulator import ChannelEmulator as ChannelEmulator
from .emulator import ConstantLatency as ConstantLatency
from .emulator import Delivery as Delivery
from .emulator import DeliveryQueue as DeliveryQueue
from .emulator import Fate as Fate
from .emulator import Faults as Faults
from .emulator import FrameRecord as FrameRecord
from .emulator import UniformLatency as UniformLatency
from .emulator import flip_bits as flip_bits
from .errors import FrameAuthError as FrameAuthError
from .errors import FrameCRCError as FrameCRCError
from .errors import FrameError as FrameError
from .errors import FrameMalformed as FrameMalformed
from .errors import FrameReplayed as FrameReplayed
from .errors import FrameTruncated as FrameTruncated
from .errors import FrameVersionError as FrameVersionError
from .errors import KeyFileError as KeyFileError
from .errors import MessageRefused as MessageRefused
from .errors import NetworkError as NetworkError
from .errors import NetworkUsageError as NetworkUsageError
from .errors import PeerSilent as PeerSilent
from .errors import ReceiveTimeout as ReceiveTimeout
from .frame import CRC_BITS as CRC_BITS
from .frame import DEFAULT_TAG_BITS as DEFAULT_TAG_BITS
from .frame import FRAME_VERSION as FRAME_VERSION
from .frame import MAX_TAG_BITS as MAX_TAG_BITS
from .frame import MIN_KEY_BYTES as MIN_KEY_BYTES
from .frame import MIN_TAG_BITS as MIN_TAG_BITS
from .frame import SEQ_BITS as SEQ_BITS
from .frame import SEQ_MAX as SEQ_MAX
from .frame import Frame as Frame
from .frame import FrameKey as FrameKey
from .frame import FrameKind as FrameKind
from .frame import ReplayWindow as ReplayWindow
from .frame import decode_frame as decode_frame
from .frame import encode_frame as encode_frame
from .frame import frame_bits as frame_bits
from .frame import frame_overhead_bits as frame_overhead_bits
from .udp import MAX_DATAGRAM_BYTES as MAX_DATAGRAM_BYTES
from .udp import Datagram as Datagram
from .udp import UdpEndpoint as UdpEndpoint
from .udp import ipv6_loopback_available as ipv6_loopback_available
from .udp import open_endpoint as open_endpoint

__all__ = [
    "CRC_BITS",
    "DEFAULT_TAG_BITS",
    "FRAME_VERSION",
    "MAX_DATAGRAM_BYTES",
    "MAX_TAG_BITS",
    "MIN_KEY_BYTES",
    "MIN_TAG_BITS",
    "SEQ_BITS",
    "SEQ_MAX",
    "ChannelConfig",
    "ChannelEmulator",
    "Clock",
    "ConstantLatency",
    "Datagram",
    "Delivery",
    "DeliveryQueue",
    "Fate",
    "Faults",
    "Frame",
    "FrameAuthError",
    "FrameCRCError",
    "FrameError",
    "FrameKey",
    "FrameKind",
    "FrameMalformed",
    "FrameRecord",
    "FrameReplayed",
    "FrameTruncated",
    "FrameVersionError",
    "KeyFileError",
    "MessageRefused",
    "NetworkError",
    "NetworkUsageError",
    "PeerSilent",
    "ReceiveTimeout",
    "ReplayWindow",
    "UdpEndpoint",
    "UniformLatency",
    "VirtualClock",
    "WallClock",
    "decode_frame",
    "encode_frame",
    "flip_bits",
    "frame_bits",
    "frame_overhead_bits",
    "ipv6_loopback_available",
    "open_endpoint",
]
