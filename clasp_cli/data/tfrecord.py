"""TFRecord files and tf.train.Example messages, read and written without TensorFlow.

A TFRecord file is a sequence of records, each framed as
    uint64 length | uint32 masked_crc32c(length) | data[length] | uint32 masked_crc32c(data)
(little-endian). An Example is a protobuf: Example{features=1: Features{feature=1: map<string,
Feature>}}, Feature{bytes_list=1 | float_list=2 | int64_list=3}, each a `repeated value = 1`.
Only what the BAIR archive uses is decoded; anything malformed is a ClaspError naming the file.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from clasp_cli.errors import ClaspError

try:  # optional C CRC-32C (`pip install 'clasp[bair]'`): ~100x faster, for the 30 GB archive
    from google_crc32c import value as _fast_crc
except ImportError:
    _fast_crc = None

_POLY = 0x82F63B78  # CRC-32C (Castagnoli), reflected
_MASK_DELTA = 0xA282EAD8
_LANES = 512  # the vectorised CRC splits a long message into this many equal chunks


def _make_table() -> np.ndarray:
    t = np.arange(256, dtype=np.uint32)
    for _ in range(8):
        t = np.where(t & 1, (t >> 1) ^ np.uint32(_POLY), t >> 1).astype(np.uint32)
    return t


_TABLE = _make_table()
_TABLE_LIST = [int(v) for v in _TABLE]


def _crc_scalar(data: bytes, crc: int = 0xFFFFFFFF) -> int:
    t = _TABLE_LIST
    for b in data:
        crc = t[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc


@lru_cache(maxsize=64)
def _shift_tables(n: int) -> tuple[list[int], ...]:
    """Four 256-entry tables of the linear map 'run n zero bytes through the raw CRC register'."""
    state = (np.uint32(1) << np.arange(32, dtype=np.uint32)).astype(np.uint32)  # the 32 basis states
    for _ in range(n):
        state = _TABLE[state & 0xFF] ^ (state >> 8)
    tables = np.zeros((4, 256), np.uint32)
    v = np.arange(256)
    for k in range(4):
        for bit in range(8):
            tables[k] ^= np.where((v >> bit) & 1, state[8 * k + bit], 0).astype(np.uint32)
    return tuple([int(x) for x in row] for row in tables)


def crc32c(data: bytes) -> int:
    """CRC-32C of `data`: the C implementation when installed, else numpy's."""
    return _fast_crc(data) if _fast_crc is not None else crc32c_numpy(data)


def crc32c_numpy(data: bytes) -> int:
    """CRC-32C of `data` in numpy (~30 MB/s). Long messages are split into equal chunks whose raw CRCs are computed
    side by side with numpy and chained by the CRC's linearity: raw(A‖B) = shift_|B|(raw(A)) ⊕ raw(B)."""
    n = len(data)
    if n < 4 * _LANES:
        return _crc_scalar(data) ^ 0xFFFFFFFF
    length = -(-n // _LANES)
    buf = np.zeros(_LANES * length, np.uint8)
    # Leading zeros leave a zero register unchanged, so padding in front is free; the initial
    # register 0xFFFFFFFF equals XOR-ing the first four message bytes with 0xFF.
    buf[-n:] = np.frombuffer(data, np.uint8)
    buf[-n : -n + 4] ^= 0xFF
    chunks = buf.reshape(_LANES, length).T.astype(np.uint32)
    crc = np.zeros(_LANES, np.uint32)
    for col in chunks:
        crc = _TABLE[(crc ^ col) & 0xFF] ^ (crc >> 8)
    t0, t1, t2, t3 = _shift_tables(length)
    total = 0
    for c in crc.tolist():
        total = t0[total & 0xFF] ^ t1[(total >> 8) & 0xFF] ^ t2[(total >> 16) & 0xFF] ^ t3[total >> 24] ^ c
    return total ^ 0xFFFFFFFF


def masked_crc(data: bytes) -> int:
    """TFRecord's masked CRC-32C."""
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & 0xFFFFFFFF


@dataclass(frozen=True)
class RecordIndex:
    """Where one record's data lies in its file."""

    path: Path
    offset: int
    length: int
    crc: int


def index_records(path: Path) -> list[RecordIndex]:
    """Scan a TFRecord file's framing (length CRCs checked, data skipped): one entry per record."""
    path = Path(path)
    out = []
    size = path.stat().st_size
    with open(path, "rb") as fh:
        pos = 0
        while pos < size:
            head = fh.read(12)
            if len(head) < 12:
                raise ClaspError(f"{path}: truncated record header at byte {pos} (record {len(out)})")
            (length,) = struct.unpack("<Q", head[:8])
            if struct.unpack("<I", head[8:])[0] != masked_crc(head[:8]):
                raise ClaspError(f"{path}: corrupt record {len(out)} (length checksum mismatch at byte {pos})")
            if pos + 12 + length + 4 > size:
                raise ClaspError(f"{path}: record {len(out)} is truncated ({length} bytes announced at byte {pos})")
            fh.seek(length, 1)
            (crc,) = struct.unpack("<I", fh.read(4))
            out.append(RecordIndex(path, pos + 12, length, crc))
            pos += 12 + length + 4
    return out


def read_record(rec: RecordIndex, verify: bool = True) -> bytes:
    """One record's data, its checksum verified."""
    with open(rec.path, "rb") as fh:
        fh.seek(rec.offset)
        data = fh.read(rec.length)
    if len(data) != rec.length:
        raise ClaspError(f"{rec.path}: record at byte {rec.offset - 12} is truncated")
    if verify and masked_crc(data) != rec.crc:
        raise ClaspError(f"{rec.path}: corrupt record at byte {rec.offset - 12} (data checksum mismatch)")
    return data


def write_records(path: Path, records: list[bytes]) -> None:
    """Write records with TFRecord framing."""
    with open(path, "wb") as fh:
        for data in records:
            head = struct.pack("<Q", len(data))
            fh.write(head + struct.pack("<I", masked_crc(head)) + data + struct.pack("<I", masked_crc(data)))


# --- protobuf wire format: the subset tf.train.Example needs ---


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if pos >= len(buf) or shift > 63:
            raise ValueError("truncated varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7


def _fields(buf: bytes) -> Iterator[tuple[int, int, bytes | int]]:
    """(field number, wire type, value) of a message; length-delimited values as bytes."""
    pos = 0
    while pos < len(buf):
        key, pos = _varint(buf, pos)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _varint(buf, pos)
        elif wire == 2:
            n, pos = _varint(buf, pos)
            if pos + n > len(buf):
                raise ValueError("truncated field")
            value, pos = buf[pos : pos + n], pos + n
        elif wire == 5:
            value, pos = buf[pos : pos + 4], pos + 4
        elif wire == 1:
            value, pos = buf[pos : pos + 8], pos + 8
        else:
            raise ValueError(f"unsupported wire type {wire}")
        yield field, wire, value


def _feature(buf: bytes) -> list[bytes] | np.ndarray:
    for kind, _, inner in _fields(buf):
        if kind == 1:  # BytesList
            return [bytes(v) for f, w, v in _fields(inner) if f == 1 and w == 2]
        if kind == 2:  # FloatList: packed (wire 2) or not (wire 5)
            parts = [v for f, _, v in _fields(inner) if f == 1]
            return np.frombuffer(b"".join(parts), "<f4").copy()
        if kind == 3:  # Int64List
            vals: list[int] = []
            for f, w, v in _fields(inner):
                if f != 1:
                    continue
                if w == 0:
                    vals.append(v)
                else:
                    p = 0
                    while p < len(v):
                        x, p = _varint(v, p)
                        vals.append(x)
            return np.array([x - (1 << 64) if x >= 1 << 63 else x for x in vals], np.int64)
    return []


def parse_example(data: bytes) -> dict[str, list[bytes] | np.ndarray]:
    """A serialized tf.train.Example as {feature name: list of bytes | float32 array | int64 array}."""
    out: dict[str, list[bytes] | np.ndarray] = {}
    for f, w, features in _fields(data):
        if f != 1 or w != 2:
            continue
        for g, w2, entry in _fields(features):
            if g != 1 or w2 != 2:
                continue
            key, value = None, b""
            for h, _, v in _fields(entry):
                if h == 1:
                    key = bytes(v).decode()
                elif h == 2:
                    value = v
            if key is not None:
                out[key] = _feature(value)
    return out


def _encode_varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _len_field(field: int, payload: bytes) -> bytes:
    return _encode_varint(field << 3 | 2) + _encode_varint(len(payload)) + payload


def encode_example(features: dict[str, bytes | np.ndarray]) -> bytes:
    """Serialize {name: bytes (one BytesList value) | float array (packed FloatList)} as an Example."""
    entries = b""
    for key, value in features.items():
        if isinstance(value, bytes):
            feature = _len_field(1, _len_field(1, value))
        else:
            feature = _len_field(2, _len_field(1, np.asarray(value, "<f4").tobytes()))
        entries += _len_field(1, _len_field(1, key.encode()) + _len_field(2, feature))
    return _len_field(1, entries)
