"""CanCodec: the logical messages of the host link <-> CAN frame records, with cantools on
the DBC (firmware/protocol/rat_hil.dbc, the CAN link's one schema; docs/can.md).

Each logical message is the dialect message of the same fields (codec.MAVLINK_NAMES); on CAN
that is the DBC messages whose attribute RatMessage names it, segment RatSegment k of
RatSegments n, sent by one node (HOST, FIRMWARE, SITL: the DBC's senders, so the host's and
the firmware's heartbeat, and the firmware's and the SITL's status text, are different
identifiers). Array fields are the signals <field>_<i>, char[] fields their bytes.

Receive: the segments of one sender's message arrive in order (one TX FIFO per node); a
segment out of order drops the partial message (rx_errors), a partial message older than
expire()'s age is dropped (expired), error frames and frames that are no segment the host
receives (foreign identifiers, another host's frames) are counted and dropped.

Signing (docs/can.md, "RAT_AUTH, exactly"): every host message is followed by RAT_AUTH
(counter u32, mac u32 = the first 4 bytes, little-endian, of SHA-256(key || (id u16 LE ||
data[8]) per segment || counter u32 LE)). Paired, the firmware follows each of its messages
with RAT_FW_AUTH (the newest host counter it accepted, and the same MAC of its segments): a
host that signs holds every cluster state, on-board action and tick telemetry until it
verifies, and drops one that does not, or that is older than the hello of its session
(`forged`; issue 26: any node can send the firmware's identifiers).
"""

from __future__ import annotations

import dataclasses
import hashlib
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rat_hil.link import messages as lm
from rat_hil.link.can_record import (
    FLAG_ERROR,
    FLAG_EXTENDED,
    FLAG_REMOTE,
    ID_MASK,
    RECORD_LEN,
    Frame,
    RecordBuffer,
)
from rat_hil.link.codec import MAVLINK_NAMES, LinkCodec

REPO = Path(__file__).resolve().parents[2]
DBC_PATH = REPO / "firmware" / "protocol" / "rat_hil.dbc"
#: the DBC's nodes (BU_) and what each end of the link receives
HOST, FIRMWARE, SITL = "HOST", "FIRMWARE", "SITL"
RECEIVES = {HOST: (FIRMWARE, SITL), FIRMWARE: (HOST,), SITL: (HOST,)}
#: the DBC message (RatMessage) that authenticates the host message before it
AUTH = "RAT_AUTH"
#: ... and the firmware message before it (issue 26)
FW_AUTH = "RAT_FW_AUTH"
#: what a signing host takes from the firmware only with a valid RAT_FW_AUTH: what reaches
#: the safety chain and the policy
AUTHENTICATED = (lm.ClusterReport, lm.OnboardAction, lm.TickTelemetry)

_db_cache: dict[Path, Any] = {}
_HEAD = struct.Struct("<IB")  # a record's identifier word and dlc


def load_dbc(path: Path = DBC_PATH) -> Any:
    """The cantools database of the DBC (loaded once per process)."""
    import cantools

    db = _db_cache.get(path)
    if db is None:
        db = _db_cache[path] = cantools.database.load_file(str(path))
    return db


def _attr(msg: Any, name: str) -> Any:
    return msg.dbc.attributes[name].value


@dataclass(frozen=True)
class Layout:
    """One logical message as one sender's segments (cantools messages, in order)."""

    cls: type
    sender: str
    segments: tuple[Any, ...]
    #: field -> its signals (one for a scalar, n for an array / char[n]); str fields as bytes
    signals: dict[str, tuple[str, ...]]
    text_fields: frozenset[str]

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(int(m.frame_id) for m in self.segments)


def layouts(db: Any | None = None) -> dict[tuple[type, str], Layout]:
    """(logical class, sender) -> its Layout, for every DBC message of the host link."""
    db = db or load_dbc()
    by_name = {name: cls for cls, name in MAVLINK_NAMES.items()}
    groups: dict[tuple[str, str], list[Any]] = {}
    for m in db.messages:
        groups.setdefault((_attr(m, "RatMessage"), m.senders[0]), []).append(m)
    out: dict[tuple[type, str], Layout] = {}
    for (name, sender), segs in groups.items():
        cls = by_name.get(name)
        if cls is None:
            continue  # RAT_AUTH: not a logical message
        segs.sort(key=lambda m: _attr(m, "RatSegment"))
        if [_attr(m, "RatSegment") for m in segs] != list(range(_attr(segs[0], "RatSegments"))):
            raise ValueError(
                f"DBC: {name} from {sender} has segments {[_attr(m, 'RatSegment') for m in segs]}"
            )
        names = [s.name for m in segs for s in m.signals]
        signals: dict[str, tuple[str, ...]] = {}
        text = set()
        for f in dataclasses.fields(cls):
            if f.name in names:
                signals[f.name] = (f.name,)
                continue
            elems = tuple(
                n for n in names if n.rsplit("_", 1)[0] == f.name and n.rsplit("_", 1)[1].isdigit()
            )
            if elems:
                signals[f.name] = tuple(sorted(elems, key=lambda n: int(n.rsplit("_", 1)[1])))
                if f.type == "str" or f.type is str:
                    text.add(f.name)
        out[(cls, sender)] = Layout(cls, sender, tuple(segs), signals, frozenset(text))
    return out


@dataclass
class CanCodecStats:
    """Counters of one CanCodec (the CAN analogue of codec.CodecStats)."""

    frames: int = 0  # frame records received
    messages: int = 0  # logical messages assembled
    frames_out: int = 0
    messages_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    rx_errors: int = 0  # segments out of order, short frames, undecodable messages
    expired: int = 0  # partial messages given up by expire()
    error_frames: int = 0  # error frames the bus reported
    foreign: int = 0  # identifiers outside the DBC, extended or remote frames
    not_for_us: int = 0  # DBC frames this end does not receive (another host's, our echo)
    auth_frames: int = 0  # RAT_AUTH frames seen (not ours to check: the firmware does)
    fw_auth_ok: int = 0  # firmware messages whose RAT_FW_AUTH verified
    #: cluster states (on-board actions, telemetry) dropped while signing: no RAT_FW_AUTH, a
    #: wrong MAC, or older than our session's hello (a forged or replayed robot message)
    forged: int = 0
    by_type: dict[str, int] = field(default_factory=dict)
    frames_out_by_type: dict[str, int] = field(default_factory=dict)


@dataclass
class _Partial:
    layout: Layout
    data: list[bytes]
    since: float


class CanCodec(LinkCodec):
    """Logical messages <-> 13-byte frame records of the DBC, as one node (HOST by default;
    the SITL encodes as SITL; a test's firmware end as FIRMWARE)."""

    name = "can"
    #: a partial message waits for at most this many bytes (the longest message's records)
    max_frame_bytes = 0

    def __init__(self, node: str = HOST, db: Any | None = None) -> None:
        if node not in RECEIVES:
            raise ValueError(f"node must be one of {sorted(RECEIVES)}, got {node!r}")
        self.node = node
        self.db = db or load_dbc()
        all_layouts = layouts(self.db)
        self._tx = {cls: lay for (cls, sender), lay in all_layouts.items() if sender == node}
        self._rx: dict[int, tuple[Layout, int]] = {}
        for lay in all_layouts.values():
            if lay.sender in RECEIVES[node]:
                for k, fid in enumerate(lay.ids):
                    self._rx[fid] = (lay, k)
        self._known = {int(m.frame_id) for m in self.db.messages}
        auth = self.db.get_message_by_name(AUTH)
        self._auth = auth
        self._auth_id = int(auth.frame_id)
        self._fw_auth = self.db.get_message_by_name(FW_AUTH)
        self._fw_auth_id = int(self._fw_auth.frame_id)
        #: a firmware message waiting for its RAT_FW_AUTH: (layout, segment data, message)
        self._held: tuple[Layout, list[bytes], lm.Message] | None = None
        #: the RAT_AUTH counter of our last hello: firmware messages must echo at least it
        self.session_floor = 0
        self.max_frame_bytes = RECORD_LEN * max(len(lay.segments) for lay in all_layouts.values())
        self.stats = CanCodecStats()
        self._buf = RecordBuffer()
        self._partial: dict[str, _Partial] = {}  # per sender: one message at a time
        self._key: bytes | None = None
        self.counter = 0  # RAT_AUTH counter of the last signed message
        self._limit: int | None = None  # end of the reserved counters (None: caller's)

    # -- encode -----------------------------------------------------------------------------
    def frames(self, msg: lm.Message) -> list[Frame]:
        """The frames of one message (segments, then RAT_AUTH when signing)."""
        lay = self._tx.get(type(msg))
        if lay is None:
            raise TypeError(
                f"{type(msg).__name__} is not a message that {self.node} sends on the CAN link"
            )
        values: dict[str, Any] = {}
        for f, sigs in lay.signals.items():
            v = getattr(msg, f)
            if f in lay.text_fields:
                raw = str(v).encode("ascii")[: len(sigs)].ljust(len(sigs), b"\0")
                values.update(zip(sigs, raw, strict=True))
            elif len(sigs) == 1 and sigs[0] == f:
                values[f] = v
            else:
                if len(v) != len(sigs):
                    raise ValueError(
                        f"{type(msg).__name__}.{f}: {len(v)} values, the DBC has {len(sigs)}"
                    )
                values.update(zip(sigs, v, strict=True))
        out = []
        for seg in lay.segments:
            part = {s.name: values[s.name] for s in seg.signals}
            out.append(Frame(int(seg.frame_id), bytes(seg.encode(part, strict=False))))
        if self._key is not None:
            out.append(self._auth_frame(out))
            if isinstance(msg, lm.Hello):
                self.session_floor = self.counter
        return out

    def encode(self, msg: lm.Message) -> bytes:
        frames = self.frames(msg)
        data = b"".join(f.record() for f in frames)
        s = self.stats
        s.messages_out += 1
        s.frames_out += len(frames)
        s.bytes_out += len(data)
        name = type(msg).__name__
        s.frames_out_by_type[name] = s.frames_out_by_type.get(name, 0) + len(frames)
        return data

    # -- signing ----------------------------------------------------------------------------
    @property
    def signing(self) -> bool:
        return self._key is not None

    def setup_signing(self, key: bytes, link_id: int = 0, counter: int | None = None) -> None:
        """Follow every message with RAT_AUTH from now on. counter: the last counter used with
        this key (the next message carries counter + 1); default: above every counter this
        host used with the key (rat_hil.link.keys.reserve_auth_counters, blocks persisted in
        the data directory). Never goes back below a counter this codec signed with."""
        from rat_hil.link import keys

        if len(key) != keys.KEY_LEN:
            raise ValueError(f"a signing key has {keys.KEY_LEN} bytes, not {len(key)}")
        self._key = bytes(key)
        if counter is None:
            first, self._limit = keys.reserve_auth_counters(self._key, self.counter + 1)
            start = first - 1
        else:
            start, self._limit = int(counter), None
        self.counter = max(self.counter, start) & 0xFFFFFFFF

    def sign_above(self, robot_newest: int) -> int:
        """Continue above the robot's newest RAT_AUTH counter (its refusal of a hello says
        it: a counter file lost or copied from an older host); reserved and persisted."""
        from rat_hil.link import keys

        if self._key is None or int(robot_newest) <= self.counter:
            return 0
        moved = int(robot_newest) - self.counter
        first, self._limit = keys.reserve_auth_counters(self._key, int(robot_newest) + 1)
        self.counter = (first - 1) & 0xFFFFFFFF
        return moved

    def _auth_frame(self, segments: list[Frame]) -> Frame:
        assert self._key is not None
        if self.counter >= 0xFFFFFFFE:
            raise OverflowError("RAT_AUTH counter exhausted: pair the robot again (new key)")
        if self._limit is not None and self.counter + 1 >= self._limit:
            from rat_hil.link import keys

            _, self._limit = keys.reserve_auth_counters(self._key, self.counter + 1)
        self.counter += 1
        mac = auth_mac(self._key, segments, self.counter)
        data = self._auth.encode({"counter": self.counter, "mac": mac}, strict=False)
        return Frame(self._auth_id, bytes(data))

    # -- decode -----------------------------------------------------------------------------
    def feed(self, data: bytes) -> list[lm.Message]:
        self.stats.bytes_in += len(data)
        out: list[lm.Message] = []
        now = time.monotonic()
        for record in self._buf.feed(data):
            msg = self._frame(record, now)
            if msg is not None:
                out.append(msg)
        return out

    def _frame(self, record: bytes, now: float) -> lm.Message | None:
        s = self.stats
        s.frames += 1
        # (unpacked here, not through can_record.frame_of: this runs for every frame)
        word, dlc = _HEAD.unpack_from(record)
        if word & FLAG_ERROR:
            s.error_frames += 1
            return None
        can_id = word & ID_MASK
        if word & (FLAG_EXTENDED | FLAG_REMOTE) or can_id not in self._known or dlc > 8:
            s.foreign += 1
            return None
        if can_id == self._auth_id:
            s.auth_frames += 1
            return None
        if can_id == self._fw_auth_id:
            return self._fw_authenticated(record, dlc) if self.node == HOST else None
        hit = self._rx.get(can_id)
        if hit is None:
            s.not_for_us += 1
            return None
        lay, k = hit
        if self._held is not None and lay.sender == FIRMWARE:
            self._held = None  # the firmware's next message came first: no RAT_FW_AUTH
            s.forged += 1
        seg = lay.segments[k]
        partial = self._partial.get(lay.sender)
        if k == 0:
            if partial is not None:  # the sender started another message: that one is lost
                s.rx_errors += 1
            partial = self._partial[lay.sender] = _Partial(lay, [], now)
        elif partial is None or partial.layout is not lay or len(partial.data) != k:
            if partial is not None:
                del self._partial[lay.sender]
            s.rx_errors += 1  # out of order: the partial message and this segment go
            return None
        if dlc < seg.length:
            del self._partial[lay.sender]
            s.rx_errors += 1  # shorter than the segment: refused, as by the firmware
            return None
        partial.data.append(record[5 : 5 + dlc])
        if len(partial.data) < len(lay.segments):
            return None
        del self._partial[lay.sender]
        msg = self._assemble(lay, partial.data)
        if (
            msg is not None
            and self._key is not None
            and lay.sender == FIRMWARE
            and isinstance(msg, AUTHENTICATED)
        ):
            self._held = (lay, partial.data, msg)  # acts when its RAT_FW_AUTH verifies
            return None
        return msg

    def _fw_authenticated(self, record: bytes, dlc: int) -> lm.Message | None:
        """RAT_FW_AUTH: the held firmware message if its MAC verifies and it echoes a host
        counter no older than our session's hello; otherwise it is dropped (forged)."""
        held, self._held = self._held, None
        if held is None or self._key is None:
            return None  # (the MAC of a message we take unchecked)
        lay, data, msg = held
        try:
            a = self._fw_auth.decode(bytes(record[5 : 5 + dlc]), decode_choices=False)
        except Exception:  # noqa: BLE001 - cantools raises several kinds for bad data
            a = None
        segs = [Frame(fid, bytes(d)) for fid, d in zip(lay.ids, data, strict=True)]
        if (
            a is None
            or auth_mac(self._key, segs, int(a["counter"])) != int(a["mac"])
            or int(a["counter"]) < self.session_floor
        ):
            self.stats.forged += 1
            return None
        self.stats.fw_auth_ok += 1
        return msg

    def _assemble(self, lay: Layout, data: list[bytes]) -> lm.Message | None:
        values: dict[str, Any] = {}
        try:
            for seg, d in zip(lay.segments, data, strict=True):
                values.update(seg.decode(d[: seg.length], decode_choices=False))
        except Exception:  # noqa: BLE001 - cantools raises several kinds for bad data
            self.stats.rx_errors += 1
            return None
        fields: dict[str, Any] = {}
        for f, sigs in lay.signals.items():
            if f in lay.text_fields:
                raw = bytes(int(values[n]) for n in sigs)
                fields[f] = raw.split(b"\0", 1)[0].decode("ascii", "replace")
            elif len(sigs) == 1 and sigs[0] == f:
                fields[f] = values[f]
            else:
                fields[f] = tuple(values[n] for n in sigs)
        if lay.cls is lm.StatusText:
            fields["from_sitl"] = lay.sender == SITL
        s = self.stats
        s.messages += 1
        name = lay.cls.__name__
        s.by_type[name] = s.by_type.get(name, 0) + 1
        return lay.cls(**fields)

    def expire(self, max_age_s: float) -> list[lm.Message]:
        if self._held is not None:  # its RAT_FW_AUTH follows at once, or never
            self._held = None
            self.stats.forged += 1
        now = time.monotonic()
        for sender, p in list(self._partial.items()):
            if now - p.since >= max_age_s:
                del self._partial[sender]
                self.stats.expired += 1
                self.stats.rx_errors += 1
        return []

    def pending_segments(self) -> int:
        return sum(len(p.data) for p in self._partial.values())


def auth_mac(key: bytes, segments: list[Frame], counter: int) -> int:
    """RAT_AUTH's mac of a message's segments (docs/can.md, "RAT_AUTH, exactly")."""
    h = hashlib.sha256(key)
    for f in segments:
        h.update(struct.pack("<H", f.can_id) + f.data.ljust(8, b"\0"))
    h.update(struct.pack("<I", counter & 0xFFFFFFFF))
    return int.from_bytes(h.digest()[:4], "little")
