"""Minimal ros2msg schemas with XCDR1 little-endian payloads (what Foxglove reads natively).

A :class:`MessageType` is a flat list of (type, name) fields. Supported types: float64, uint32,
uint8, bool, string, and arrays ``T[N]`` (fixed) and ``T[]`` (sequence) of the numeric types.
Fixed-layout types encode through one precompiled ``struct.Struct`` (the hot path).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation
_SCALARS = {"float64": ("d", 8), "uint32": ("I", 4), "uint8": ("B", 1), "bool": ("?", 1)}


@dataclass(frozen=True)
class MessageType:
    name: str  # e.g. "rotor_cosim/msg/PlantStep"
    fields: tuple[tuple[str, str], ...]
    _fixed: struct.Struct | None = field(default=None, compare=False, repr=False)
    _prefix: tuple | None = field(default=None, compare=False, repr=False)  # (struct, n_fields, tail_code)
    _layout: tuple = field(default=(), compare=False, repr=False)
    _array_fields: tuple = field(default=(), compare=False, repr=False)
    _has_arrays: bool = field(default=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_layout", tuple(_parse(t) for t, _ in self.fields))
        object.__setattr__(self, "_array_fields", tuple("[" in t for t, _ in self.fields))
        object.__setattr__(self, "_has_arrays", any(self._array_fields))
        fmt, offset = "<", 0
        for i, (base, count) in enumerate(self._layout):
            if base == "string" or count is None:
                # fast path for a fixed prefix followed by exactly one numeric sequence (e.g. CAN data)
                if i == len(self._layout) - 1 and base != "string":
                    code, size = _SCALARS[base]
                    pad4 = (-offset) % 4
                    object.__setattr__(self, "_prefix", (struct.Struct(fmt + "x" * pad4 + "I"), i, code, size,
                                                         offset + pad4 + 4))
                return
            code, size = _SCALARS[base]
            pad = (-offset) % size
            fmt += "x" * pad + code * count
            offset += pad + size * count
        object.__setattr__(self, "_fixed", struct.Struct(fmt))

    def numpy_dtype(self) -> np.dtype:
        """Structured dtype of a fixed-layout payload after its 4-byte header: fields by name, CDR offsets."""
        if self._fixed is None:
            raise ValueError(f"{self.name}: no fixed layout (it has a string or a sequence)")
        names, formats, offsets, offset = [], [], [], 0
        kinds = {"float64": "<f8", "uint32": "<u4", "uint8": "u1", "bool": "?"}
        for (_typ, fname), (base, count) in zip(self.fields, self._layout, strict=True):
            size = _SCALARS[base][1]
            offset += (-offset) % size
            names.append(fname)
            formats.append((kinds[base], (count,)) if count > 1 or "[" in _typ else kinds[base])
            offsets.append(offset)
            offset += size * count
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": self._fixed.size})

    def float_slices(self) -> dict[str, slice]:
        """Where each field sits in the float64 block of an all-float64 type (for filling rows by name)."""
        out, pos = {}, 0
        for (_typ, fname), (base, count) in zip(self.fields, self._layout, strict=True):
            if base != "float64":
                raise ValueError(f"{self.name}.{fname} is {base}, not float64")
            out[fname] = slice(pos, pos + count)
            pos += count
        return out

    @property
    def schema_text(self) -> str:
        return "\n".join(f"{t} {n}" for t, n in self.fields) + "\n"

    def encode(self, *values) -> bytes:
        """Encode field values in declaration order (arrays as sequences/ndarrays)."""
        if self._fixed is not None:
            if not self._has_arrays:
                return _HEADER + self._fixed.pack(*values)
            flat = []
            for is_array, v in zip(self._array_fields, values, strict=True):
                if not is_array:
                    flat.append(v)
                elif isinstance(v, tuple | list):
                    flat.extend(v)
                else:
                    flat.extend(np.asarray(v).ravel().tolist())
            return _HEADER + self._fixed.pack(*flat)
        if self._prefix is not None:
            st, n_fixed, code, size, end = self._prefix
            tail = values[n_fixed]
            if code == "B" and isinstance(tail, bytes | bytearray):
                pad = b"\x00" * ((-end) % size)
                return _HEADER + st.pack(*values[:n_fixed], len(tail)) + pad + bytes(tail)
        out = bytearray()
        for (typ, _), (base, count), v in zip(self.fields, self._layout, values, strict=True):
            if base == "string":
                data = str(v).encode() + b"\x00"
                _align(out, 4)
                out += struct.pack("<I", len(data)) + data
                continue
            code, size = _SCALARS[base]
            if count is None:
                if isinstance(v, bytes | bytearray | memoryview):
                    arr = np.frombuffer(bytes(v), dtype=np.uint8)
                else:
                    arr = np.asarray(v).ravel()
                _align(out, 4)
                out += struct.pack("<I", len(arr))
                _align(out, size)
                out += struct.pack(f"<{len(arr)}{code}", *arr.tolist())
            else:
                _align(out, size)
                vals = np.asarray(v).ravel().tolist() if count > 1 or "[" in typ else [v]
                out += struct.pack(f"<{count}{code}", *vals)
        return _HEADER + bytes(out)

    def decode(self, payload: bytes) -> dict:
        """Decode a payload into {name: value} (arrays as numpy arrays)."""
        if payload[:4] != _HEADER:
            raise ValueError(f"{self.name}: not a CDR_LE payload")
        buf = memoryview(payload)[4:]
        pos = 0
        out = {}
        for typ, name in self.fields:
            base, count = _parse(typ)
            if base == "string":
                pos += (-pos) % 4
                (n,) = struct.unpack_from("<I", buf, pos)
                pos += 4
                out[name] = bytes(buf[pos : pos + n - 1]).decode()
                pos += n
                continue
            code, size = _SCALARS[base]
            if count is None:
                pos += (-pos) % 4
                (count_v,) = struct.unpack_from("<I", buf, pos)
                pos += 4
                pos += (-pos) % size
                vals = struct.unpack_from(f"<{count_v}{code}", buf, pos)
                pos += size * count_v
                out[name] = np.array(vals) if base != "uint8" else bytes(vals)
            else:
                pos += (-pos) % size
                vals = struct.unpack_from(f"<{count}{code}", buf, pos)
                pos += size * count
                out[name] = np.array(vals) if "[" in typ else vals[0]
        return out


def encode_f64_block(block: np.ndarray) -> bytes:
    """Payload of an all-float64 message from one contiguous array (the master's hot path)."""
    return _HEADER + block.astype("<f8", copy=False).tobytes()


def _parse(typ: str) -> tuple[str, int | None]:
    if typ.endswith("[]"):
        return typ[:-2], None
    if typ.endswith("]"):
        base, n = typ[:-1].split("[")
        return base, int(n)
    return typ, 1


def _align(out: bytearray, size: int) -> None:
    out += b"\x00" * ((-len(out)) % size)


def parse_schema(name: str, text: str) -> MessageType:
    """Rebuild a MessageType from its ros2msg text (for reading logs)."""
    fields = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            typ, fname = line.split()[:2]
            fields.append((typ, fname))
    return MessageType(name, tuple(fields))
