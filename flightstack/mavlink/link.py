"""UDP links chosen by URL with pymavlink's conventions, under a small socket layer of our own.

- ``udpin:HOST:PORT`` (or ``udp:``): bind and answer the peers that sent a valid MAVLink message; peers are
  bounded in number and forgotten after a silence (sim time).
- ``udpout:HOST:PORT``: send to that address (from an ephemeral port, or the one given as ``bind_port``,
  as PX4 SITL binds 18570 and sends to 14550); whoever answers validly becomes a peer too.

Each datagram is parsed from a clean parser state by pymavlink's generated parser (robust mode), so a
truncated frame cannot swallow the next datagram. Bad frames (CRC, length, prefix) and unknown message ids
are dropped and counted, never returned; nothing from a datagram can raise out of `poll`. With signing on
(`set_signing`), every frame then passes the link's SignatureChecker (signing.py) and what it rejects is counted
by kind; only a sender of an authenticated frame becomes a peer.
"""

from __future__ import annotations

import errno
import socket
from dataclasses import dataclass, field
from types import ModuleType

from flightstack.mavlink.fastpack import FramePacker
from flightstack.mavlink.signing import SignatureChecker, Verdict, configure_outgoing

#: How many peers a udpin link answers at most, and how long (sim s) a silent peer is remembered.
MAX_PEERS = 8
PEER_TIMEOUT_S = 10.0
#: Datagrams read per poll at most (bounds the work one tick can be made to do).
MAX_DATAGRAMS_PER_POLL = 512
MAX_DATAGRAM_BYTES = 65535
#: Only this much of a datagram is parsed (PX4 SITL's receive buffer, 1600 * 5 bytes; MAVLink senders pack at
#: most an MTU): pymavlink takes ~10 ms for 64 kB of junk, so a flood of 65,507-byte datagrams stalled the loop.
MAX_PARSED_BYTES = 8000
#: Outgoing frames are packed several to a datagram up to this size (as PX4 does), then sent by flush().
MAX_SEND_DATAGRAM = 1400


class LinkUrlError(ValueError):
    """A --mavlink URL that cannot be used."""


@dataclass(frozen=True)
class LinkUrl:
    """A parsed link URL: mode ``udpin`` or ``udpout``, host and port."""

    mode: str
    host: str
    port: int

    @classmethod
    def parse(cls, text: str) -> LinkUrl:
        """Parse ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` / ``udpout:HOST:PORT``."""
        scheme, sep, rest = text.partition(":")
        if not sep or scheme not in ("udpin", "udp", "udpout"):
            raise LinkUrlError(f"unsupported link {text!r}: use udpin:HOST:PORT or udpout:HOST:PORT")
        host, sep, port_text = rest.rpartition(":")
        if not sep or not host:
            raise LinkUrlError(f"link {text!r} needs HOST:PORT")
        try:
            port = int(port_text)
        except ValueError:
            raise LinkUrlError(f"link {text!r}: port {port_text!r} is not a number") from None
        if not 0 < port < 65536 and not (port == 0 and scheme != "udpout"):
            raise LinkUrlError(f"link {text!r}: port must be 1-65535")
        return cls("udpout" if scheme == "udpout" else "udpin", host, port)


@dataclass
class LinkStats:
    """Counters of one link."""

    datagrams: int = 0
    messages: int = 0
    dropped_bad: int = 0  # CRC, length, prefix, undecodable
    dropped_unknown: int = 0  # message id not in the dialect
    dropped_incomplete: int = 0  # a frame cut off by the end of its datagram (its bytes are dropped)
    dropped_oversize: int = 0  # datagrams longer than MAX_PARSED_BYTES (the rest is not parsed)
    dropped_peer_limit: int = 0
    sent: int = 0
    send_errors: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)
    # signing (signing.Verdict values): accepted ...
    signed_ok: int = 0
    unsigned_accepted: int = 0
    # ... and rejected
    rejected_unsigned: int = 0
    rejected_mavlink1: int = 0
    rejected_bad_signature: int = 0
    rejected_replayed: int = 0
    rejected_too_old: int = 0


class UdpLink:
    """One MAVLink UDP link with its own sequence numbers, parser, peers and stream profile."""

    def __init__(self, url: LinkUrl | str, dialect: ModuleType, system_id: int, component_id: int,
                 profile: str = "normal", bind_port: int | None = None, name: str = "") -> None:
        self.url = LinkUrl.parse(url) if isinstance(url, str) else url
        self.profile = profile
        self.name = name or f"{self.url.mode}:{self.url.host}:{self.url.port}"
        self.dialect = dialect
        self.mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        #: frames as pymavlink's msg.pack(mav), bit for bit, at less CPU per frame (flightstack.mavlink.fastpack)
        self.packer = FramePacker(self.mav)
        self._pack = self.packer.pack
        self._parser = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser.robust_parsing = True
        self.stats = LinkStats()
        self.peers: dict[tuple[str, int], float] = {}
        #: how many peers it answers at most (a ground station's socket that a swarm sends to: one per vehicle)
        self.max_peers = MAX_PEERS
        #: Silence (sim s) after which a peer is forgotten; the app scales PEER_TIMEOUT_S by the speedup.
        self.peer_timeout_s = PEER_TIMEOUT_S
        self.remote: tuple[str, int] | None = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
        except OSError:
            pass
        try:
            if self.url.mode == "udpin":
                self.sock.bind((self.url.host, self.url.port))
            else:
                self.remote = (socket.gethostbyname(self.url.host), self.url.port)
                local = "127.0.0.1" if self.remote[0].startswith("127.") else "0.0.0.0"
                self.sock.bind((local, bind_port or 0))
        except OSError as exc:
            self.sock.close()
            raise LinkUrlError(f"cannot open {self.name}: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self._pending: dict[tuple[str, int], bytearray] = {}
        self._dests: list[tuple[str, int]] | None = None  # destinations(), recomputed when the peers change
        self._broadcast = bytearray()  # frames for every destination, sent by flush
        self.signing: SignatureChecker | None = None
        self.link_id = 0

    def set_signing(self, checker: SignatureChecker | None, link_id: int) -> None:
        """Check incoming frames with `checker` (shared by the system's links) and sign outgoing ones with its key
        under signature link id `link_id`; a checker without a key means unsigned."""
        self.signing = checker if checker is not None and checker.enabled else None
        self.link_id = link_id
        configure_outgoing(self.mav, self.signing.key if self.signing else None, link_id)

    @property
    def local_port(self) -> int:
        """The UDP port this link is bound to."""
        return self.sock.getsockname()[1]

    def destinations(self) -> list[tuple[str, int]]:
        """Where telemetry goes: the fixed remote (udpout) and the live peers."""
        if self._dests is None:
            out = list(self.peers)
            if self.remote is not None and self.remote not in self.peers:
                out.append(self.remote)
            self._dests = out
        return self._dests

    def _reset_parser(self) -> None:
        p = self._parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = self.dialect.HEADER_LEN_V1 + 2
        p.have_prefix_error = False

    def _parse(self, data: bytes) -> tuple[list, bool]:
        """The accepted messages of one datagram, and whether any of them was authenticated (peer-worthy)."""
        self._reset_parser()
        good = []
        authenticated = False
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # a datagram must never take the vehicle down; count and drop it
            self.stats.dropped_bad += 1
            return good, False
        if self._parser.buf_len() > 0:
            self.stats.dropped_incomplete += 1
        checker = self.signing
        stats = self.stats
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                stats.dropped_bad += 1
            elif kind.startswith("UNKNOWN"):  # never trusted, never acted on, signed or not
                stats.dropped_unknown += 1
            elif checker is None:
                good.append(msg)
                authenticated = True
            else:
                verdict = checker.check(msg)
                setattr(stats, verdict.value, getattr(stats, verdict.value) + 1)
                if verdict.accepted:
                    good.append(msg)
                    authenticated = authenticated or verdict is Verdict.SIGNED
        return good, authenticated

    def poll(self, now_s: float, limit: int = MAX_DATAGRAMS_PER_POLL) -> list[tuple[object, tuple[str, int]]]:
        """Read what is waiting (at most `limit` datagrams): the valid messages with their sender address."""
        out = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM_BYTES)
            except BlockingIOError:
                break
            except OSError as exc:  # e.g. ICMP port unreachable reported on the next call
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue
                break
            self.stats.datagrams += 1
            if len(data) > MAX_PARSED_BYTES:
                self.stats.dropped_oversize += 1
                data = data[:MAX_PARSED_BYTES]
            msgs, authenticated = self._parse(data)
            if not msgs:
                continue
            if not authenticated:
                pass  # e.g. an unsigned HEARTBEAT on a signed link: handled, but no telemetry for its sender
            elif addr in self.peers or len(self.peers) < self.max_peers:
                if addr not in self.peers:
                    self._dests = None
                self.peers[addr] = now_s
            else:
                self.stats.dropped_peer_limit += 1
            self.stats.messages += len(msgs)
            out.extend((m, addr) for m in msgs)
        self.expire_peers(now_s)
        return out

    def expire_peers(self, now_s: float) -> None:
        """Forget peers silent for longer than peer_timeout_s (sim s)."""
        stale = [a for a, t in self.peers.items() if now_s - t > self.peer_timeout_s or t > now_s]
        for a in stale:
            del self.peers[a]
        if stale:
            self._dests = None

    def pack(self, msg) -> bytes:
        """Frame a message with this link's ids and its next sequence number (one counter per link, as PX4's
        per-channel one: receivers count lost frames by the gaps)."""
        mav = self.mav
        buf = self._pack(msg)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def send(self, msg) -> None:
        """Send to every destination (frames are gathered into one datagram per flush, as PX4 does)."""
        self.send_all((msg,))

    def send_all(self, msgs) -> None:
        """Send each message of msgs to every destination, in order (the telemetry due at one I/O tick in one call;
        frames are gathered into one datagram per flush, as PX4 does)."""
        dests = self._dests
        if dests is None:
            dests = self.destinations()
        if not dests:
            return
        mav = self.mav
        broadcast = self._broadcast
        pack = self._pack
        for msg in msgs:
            buf = pack(msg)
            mav.seq = (mav.seq + 1) & 0xFF
            if len(broadcast) + len(buf) > MAX_SEND_DATAGRAM:
                self._flush_broadcast(dests)
            broadcast += buf
        self.stats.sent += len(dests) * len(msgs)

    def send_frames(self, data: bytes, ends: list[int]) -> None:
        """Queue frames already packed with this link's ids and sequence (data: the frames back to back, ends: each
        one's end offset) for every destination, exactly as send_all queues the frames it packs."""
        dests = self._dests
        if dests is None:
            dests = self.destinations()
        if not dests:
            return
        broadcast = self._broadcast
        if len(broadcast) + len(data) <= MAX_SEND_DATAGRAM:
            broadcast += data
        else:
            start = 0
            for end in ends:
                if len(broadcast) + end - start > MAX_SEND_DATAGRAM:
                    self._flush_broadcast(dests)
                broadcast += data[start:end]
                start = end
        self.stats.sent += len(dests) * len(ends)

    def flush_telemetry(self) -> None:
        """Send the frames queued for every destination now."""
        self._flush_broadcast(self.destinations())

    def _flush_broadcast(self, dests) -> None:
        if self._broadcast:
            data = bytes(self._broadcast)
            for addr in dests:
                self._sendto(data, addr)
            self._broadcast.clear()

    def send_to(self, msg, addr: tuple[str, int]) -> None:
        """Send to one address (a reply)."""
        self.send_bytes(self.pack(msg), [addr])

    def send_bytes(self, buf: bytes, dests) -> None:
        """Queue an already framed message for each destination (sent by flush, or when a datagram fills)."""
        for addr in dests:
            pending = self._pending.get(addr)
            if pending is None:
                pending = self._pending[addr] = bytearray()
            elif len(pending) + len(buf) > MAX_SEND_DATAGRAM:
                self._sendto(bytes(pending), addr)
                pending.clear()
            pending += buf
            self.stats.sent += 1

    def has_replies(self) -> bool:
        """Whether replies are queued (sent by the next flush)."""
        return any(self._pending.values())

    def flush(self, telemetry: bool = True) -> bool:
        """Send every queued datagram: the replies first (an ACK before the STATUSTEXT its command caused), then,
        unless telemetry is False, the frames for every destination (they also go out whenever a datagram fills).
        True if a reply went out."""
        replied = False
        for addr, pending in self._pending.items():
            if pending:
                self._sendto(bytes(pending), addr)
                pending.clear()
                replied = True
        if telemetry and self._broadcast:
            self._flush_broadcast(self.destinations())
        if len(self._pending) > 4 * MAX_PEERS:
            self._pending = {a: p for a, p in self._pending.items() if p}
        return replied

    def send_now(self, data: bytes, addr: tuple[str, int]) -> None:
        """Send one datagram to addr at once, bypassing the queues (a ground station's commands)."""
        self.stats.sent += 1
        self._sendto(data, addr)

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, addr)
        except OSError:
            self.stats.send_errors += 1

    def close(self) -> None:
        """Send what is queued and close the socket."""
        try:
            self.flush()
        finally:
            self.sock.close()
