"""A skin frame over LCM: the message type, LCM's fingerprint rule, and a tolerant decoder.

The message (``LCM_DEFINITION`` below; run ``lcm-gen --python`` on it to get the reference
class) is one reading of the whole skin::

    package hybrid_ctrl_lcm;
    struct lcmt_skin_frame
    {
      int64_t utime;               // sensor clock, microseconds
      string  layout_name;         // e.g. "paper-384" (diagnostics only)
      string  layout_fingerprint;  // SkinLayout.fingerprint; the receiver checks it
      int32_t num_taxels;          // N
      float   force[num_taxels][3];// taxel k: (shear_t1, shear_t2, normal), newtons
    }

Encoding is LCM's (byte-identical to lcm-gen's Python): the 8-byte big-endian fingerprint,
then fields in order, big-endian; a string is ``uint32 len+1``, the UTF-8 bytes and a NUL;
``force`` is N x 3 big-endian float32, row-major, so taxel k sits at ``[3k:3k+3]`` of the
flattened vector, the same as the ``hand.tactile`` port.

The fingerprint follows ``lcmgen.c``: ``h = 0x12345678``; for every member
``h = S(h, name)``, ``h = S(h, type)`` for a primitive type, ``h = U(h, ndim)`` and per
dimension ``h = U(h, mode)``, ``h = S(h, size)`` (mode 0 constant, 1 variable), where
``U(h, c) = ((h << 8) ^ (h >> 55)) + c`` on signed 64-bit integers (arithmetic shift, ``c`` a
signed char) and ``S(h, s) = U(...U(U(h, len(s)), s[0])..., s[-1])``. The packed fingerprint
is that hash rotated left by one bit (plus the hashes of nested types; none here).
"""

from __future__ import annotations

import functools
import struct
from io import BytesIO
from typing import Iterable, Sequence, Tuple

import numpy as np

LCM_DEFINITION = """\
package hybrid_ctrl_lcm;

// One frame of the tactile skin; see plant/lcm_tactile.py.
struct lcmt_skin_frame
{
  int64_t utime;
  string  layout_name;
  string  layout_fingerprint;
  int32_t num_taxels;
  float   force[num_taxels][3];
}
"""

_MASK = 0xFFFFFFFFFFFFFFFF
PRIMITIVE_TYPES = ("int8_t", "int16_t", "int32_t", "int64_t", "byte", "float", "double",
                   "string", "boolean")

Member = Tuple[str, str, Sequence[str]]  # (name, type, dimension sizes)


def _signed(x: int) -> int:
    x &= _MASK
    return x - (1 << 64) if x >> 63 else x


def _update(h: int, c: int) -> int:
    c = ((c & 0xFF) ^ 0x80) - 0x80  # C's (signed) char
    return _signed(((h << 8) ^ (h >> 55)) + c)


def _update_string(h: int, s: str) -> int:
    h = _update(h, len(s))
    for ch in s.encode():
        h = _update(h, ch)
    return h


def struct_hash(members: Iterable[Member]) -> int:
    """lcm-gen's base hash of a struct of primitive members (unsigned 64-bit)."""
    h = 0x12345678
    for name, type_name, dims in members:
        h = _update_string(h, name)
        if type_name in PRIMITIVE_TYPES:
            h = _update_string(h, type_name)
        h = _update(h, len(dims))
        for size in dims:
            h = _update(h, 0 if str(size).isdigit() else 1)
            h = _update_string(h, str(size))
    return h & _MASK


def packed_fingerprint(base_hash: int) -> bytes:
    """The 8 bytes that open a message: the base hash rotated left by one bit."""
    rotated = ((base_hash << 1) & _MASK) + (base_hash >> 63)
    return struct.pack(">Q", rotated & _MASK)


SKIN_FRAME_MEMBERS: Tuple[Member, ...] = (
    ("utime", "int64_t", ()),
    ("layout_name", "string", ()),
    ("layout_fingerprint", "string", ()),
    ("num_taxels", "int32_t", ()),
    ("force", "float", ("num_taxels", "3")),
)


def _write_string(buf, s: str) -> None:
    data = s.encode("utf-8")
    buf.write(struct.pack(">I", len(data) + 1))
    buf.write(data)
    buf.write(b"\0")


def _read_string(buf) -> str:
    (length,) = struct.unpack(">I", buf.read(4))
    raw = buf.read(length)
    if len(raw) != length:
        raise ValueError("Decode error: truncated string")
    return raw[:-1].decode("utf-8", "replace")


class lcmt_skin_frame:
    """One skin frame; the interface of lcm-gen's Python classes (``encode``, ``decode``,
    ``_get_packed_fingerprint``), so Drake's ``LcmSubscriberSystem.Make`` and
    ``LcmPublisherSystem.Make`` accept it. ``force`` is anything shaped (N, 3); decoding gives
    a float32 ndarray."""

    __slots__ = ["utime", "layout_name", "layout_fingerprint", "num_taxels", "force"]
    __typenames__ = ["int64_t", "string", "string", "int32_t", "float"]
    __dimensions__ = [None, None, None, None, ["num_taxels", 3]]
    _packed_fingerprint = None

    def __init__(self):
        self.utime = 0
        self.layout_name = ""
        self.layout_fingerprint = ""
        self.num_taxels = 0
        self.force = np.zeros((0, 3), dtype=np.float32)

    def encode(self) -> bytes:
        buf = BytesIO()
        buf.write(type(self)._get_packed_fingerprint())
        self._encode_one(buf)
        return buf.getvalue()

    def _encode_one(self, buf) -> None:
        n = int(self.num_taxels)
        force = np.asarray(self.force, dtype=np.float64).reshape(-1, 3)
        if force.shape[0] < n:
            raise ValueError(f"force has {force.shape[0]} rows, num_taxels is {n}")
        buf.write(struct.pack(">q", int(self.utime)))
        _write_string(buf, self.layout_name)
        _write_string(buf, self.layout_fingerprint)
        buf.write(struct.pack(">i", n))
        buf.write(force[:n].astype(">f4").tobytes())

    @classmethod
    def decode(cls, data):
        buf = data if hasattr(data, "read") else BytesIO(bytes(data))
        if buf.read(8) != lcmt_skin_frame._get_packed_fingerprint():
            raise ValueError("Decode error")
        return cls._decode_one(buf)

    @classmethod
    def _decode_one(cls, buf):
        self = cls()
        (self.utime,) = struct.unpack(">q", buf.read(8))
        self.layout_name = _read_string(buf)
        self.layout_fingerprint = _read_string(buf)
        (self.num_taxels,) = struct.unpack(">i", buf.read(4))
        if self.num_taxels < 0:
            raise ValueError("Decode error: negative num_taxels")
        raw = buf.read(12 * self.num_taxels)
        if len(raw) != 12 * self.num_taxels:
            raise ValueError("Decode error: truncated force")
        self.force = np.frombuffer(raw, dtype=">f4").astype(np.float32).reshape(-1, 3)
        return self

    @staticmethod
    def _get_hash_recursive(parents):
        if lcmt_skin_frame in parents:
            return 0
        return struct.unpack(">Q", packed_fingerprint(struct_hash(SKIN_FRAME_MEMBERS)))[0]

    @staticmethod
    def _get_packed_fingerprint() -> bytes:
        if lcmt_skin_frame._packed_fingerprint is None:
            lcmt_skin_frame._packed_fingerprint = struct.pack(
                ">Q", lcmt_skin_frame._get_hash_recursive([]))
        return lcmt_skin_frame._packed_fingerprint

    def get_hash(self) -> int:
        return struct.unpack(">Q", lcmt_skin_frame._get_packed_fingerprint())[0]

    def __deepcopy__(self, memo=None):
        return _copy_message(self, memo)

    __copy__ = __deepcopy__

    def values(self) -> np.ndarray:
        """The 3N vector (float64) in the ``hand.tactile`` convention."""
        return np.asarray(self.force, dtype=np.float64).reshape(-1)[: 3 * self.num_taxels]


def make_skin_frame(utime: int, layout_name: str, fingerprint: str, values) -> lcmt_skin_frame:
    """A frame from a flat 3N vector (``hand.tactile`` convention), rounded to float32."""
    msg = lcmt_skin_frame()
    force = np.asarray(values, dtype=np.float32).reshape(-1, 3)  # the wire's precision
    msg.utime = int(utime)
    msg.layout_name = layout_name
    msg.layout_fingerprint = fingerprint
    msg.num_taxels = force.shape[0]
    msg.force = force
    return msg


@functools.lru_cache(maxsize=None)
def _slots(cls):
    names = []
    for klass in cls.__mro__:
        for name in getattr(klass, "__slots__", ()):
            if name not in names:
                names.append(name)
    return tuple(names)


def _copy_message(self, memo=None):
    """A cheap deep copy of a message: containers copied one level, numbers and strings
    shared. Drake copies abstract values often (``Value[object]`` clones by ``deepcopy``);
    the generic deepcopy of a 1152-float message costs ~50 us, this ~2 us."""
    out = type(self).__new__(type(self))
    for name in _slots(type(self)):
        if not hasattr(self, name):
            continue
        value = getattr(self, name)
        if isinstance(value, list):
            value = list(value)
        elif isinstance(value, np.ndarray):
            value = value.copy()
        setattr(out, name, value)
    return out


def fast_copy(lcm_type):
    """A subclass of an lcm-gen class with the cheap ``__deepcopy__`` above."""
    return type(lcm_type.__name__, (lcm_type,), {"__slots__": (), "__deepcopy__": _copy_message,
                                                 "__copy__": _copy_message})


def tolerant(lcm_type):
    """A subclass of ``lcm_type`` whose ``decode`` never raises.

    Drake's subscribers decode inside a simulator event, so a foreign or truncated message
    on the channel would abort the whole diagram. The tolerant type instead returns a default
    message with ``decode_error`` set (a string; ``None`` after a good decode), which the
    receivers turn into a fault.
    """

    def decode(data):
        try:
            msg = lcm_type.decode(data)
            out = _Tolerant()
            for name in lcm_type.__slots__:
                setattr(out, name, getattr(msg, name))
            out.decode_error = None
        except (ValueError, struct.error, UnicodeError) as error:
            out = _Tolerant()
            out.decode_error = str(error) or type(error).__name__
        return out

    def init(self):
        lcm_type.__init__(self)
        self.decode_error = None

    _Tolerant = type(f"tolerant_{lcm_type.__name__}", (lcm_type,),
                     {"__slots__": ("decode_error",), "__init__": init,
                      "decode": staticmethod(decode), "__deepcopy__": _copy_message,
                      "__copy__": _copy_message})
    return _Tolerant
