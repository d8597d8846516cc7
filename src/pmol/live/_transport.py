"""Zenoh sessions for live nodes: safe configurations and a small publish/subscribe link.

Configurations. :func:`loopback_config` is the default: a peer on 127.0.0.1 with
multicast and gossip scouting off (the learner listens on its endpoint, vehicles
connect to it), never all interfaces. :func:`load_config` reads a Zenoh JSON5 file
(``--zenoh``: other endpoints, TLS and mTLS, access control); where the file sets no
``listen`` endpoints or no ``scouting``, pmol sets them to none and off rather than
Zenoh's defaults (every interface, multicast). :func:`tls_config` writes the TLS and
mutual-TLS (client certificate) settings.

:class:`ZenohTransport` declares one publisher per key (real-time priority, ``DROP``
congestion control: a node's loop never blocks on the network; what is lost is asked
for again or ramps out), and subscribers whose callbacks only hand the message over
(Zenoh's threads must not block or call Zenoh). Sessions are closed explicitly.

Batching. :func:`loopback_config` lets Zenoh hold a message back for batching for at
most ``batch_hold_ms`` (default 0; Zenoh's own default is 1 ms) when the link is busy:
a message then leaves with the batch being filled the moment the link frees, not up to
a millisecond later. Measured with ``benchmarks/bench_live.py``'s client, 32 sources at
500 Hz (32 signed samples every 2 ms) on this 2-core machine, the share of rounds
answered within the round: the bare echo alone 82-90 % with Zenoh's 1 ms and 98.2-99.0 %
with 0; the learner node alone 79-91 % against 79-98 % (six runs each, alternated; median
95.6 %), and in the committed run, beside the echo, 95.1-97.0 % (the echo 96.9-98.9 %)
where it had made 46-59 % (``benchmarks/results/live/live.md``). Zenoh's low-latency unicast
transport (``transport/unicast/lowlatency``, no batching at all) was tried and not
chosen: the node alone made 86-99 % (the echo alone 97-98 %), every put is written in the
putting thread (a client that puts to two peers pays twice), it keeps no priorities,
and Zenoh 1.x lost puts of 45-65 KB on it without an error. A ``--zenoh`` file sets
all of this itself.

Publishers are not ``express`` by default. On the default transport a put then only
queues the message for Zenoh's transmit thread (about 2 us of the caller's CPU, against
about 35 us for an express put, which writes to the socket in the caller), and the
messages a node puts in one burst leave in one batch, hence one wake-up of the
receiver: a burst of 16 arrives whole in 0.4-0.5 ms instead of 1.5 ms. Zenoh still sends
a batch at once when nothing else is queued: batching delays messages only under
back-pressure.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pmol.errors import InputError, OptionalDependencyError
from pmol.live._faults import FaultPlan
from pmol.live._link import Packet

__all__ = [
    "DEFAULT_ENDPOINT",
    "import_zenoh",
    "loopback_config",
    "load_config",
    "tls_config",
    "ZenohTransport",
]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def import_zenoh():
    """The ``zenoh`` module, or an :class:`OptionalDependencyError` naming the extra."""
    try:
        import zenoh
    except ImportError as exc:
        raise OptionalDependencyError("eclipse-zenoh", "live", "live nodes") from exc
    return zenoh


def _check_endpoint(where: str, e: str) -> str:
    if not isinstance(e, str) or "/" not in e:
        raise InputError(where, "a Zenoh endpoint such as tcp/127.0.0.1:7447", e)
    return e


def loopback_config(
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    *,
    mode: str = "peer",
    batch_hold_ms: int = 0,
) -> Any:
    """A Zenoh config: ``mode`` with these endpoints only, scouting off.

    ``batch_hold_ms``: the longest Zenoh holds a message back to batch it while the link
    is busy (ms; Zenoh's default is 1, see the module doc).
    """
    zenoh = import_zenoh()
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("listen/endpoints", json.dumps([_check_endpoint("listen", e) for e in listen]))
    cfg.insert_json5(
        "connect/endpoints", json.dumps([_check_endpoint("connect", e) for e in connect])
    )
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    # a restarted learner is found again within 0.1 s, then within 1 s at the latest
    cfg.insert_json5(
        "connect/retry",
        json.dumps({"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}),
    )
    if isinstance(batch_hold_ms, bool) or not isinstance(batch_hold_ms, int) or batch_hold_ms < 0:
        raise InputError("batch_hold_ms", "an integer >= 0 (ms)", repr(batch_hold_ms))
    cfg.insert_json5("transport/link/tx/queue/batching/time_limit", str(batch_hold_ms))
    return cfg


def load_config(path: str | os.PathLike) -> Any:
    """A Zenoh config file, with no listening and no scouting unless it asks for them."""
    zenoh = import_zenoh()
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    try:
        cfg = zenoh.Config.from_file(str(path))
    except Exception as exc:  # zenoh raises ZError
        raise InputError(f"--zenoh {path.name}", "a valid Zenoh JSON5 config", str(exc)) from None
    if "listen" not in text:
        cfg.insert_json5("listen/endpoints", "[]")
    if "scouting" not in text:
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("scouting/gossip/enabled", "false")
    return cfg


def tls_config(
    cfg: Any,
    *,
    root_ca: str | os.PathLike,
    certificate: str | os.PathLike,
    private_key: str | os.PathLike,
    mtls: bool = True,
) -> Any:
    """Add TLS (and mutual TLS: client certificates) to ``cfg``; endpoints are ``tls/...``.

    The same certificate and key serve for listening and connecting.
    """
    files = {"root_ca": root_ca, "certificate": certificate, "private_key": private_key}
    for name, p in files.items():
        if not Path(p).is_file():
            raise InputError(name, "a PEM file", str(p))
    tls = {
        "root_ca_certificate": str(root_ca),
        "listen_certificate": str(certificate),
        "listen_private_key": str(private_key),
        "connect_certificate": str(certificate),
        "connect_private_key": str(private_key),
        "enable_mtls": bool(mtls),
        "verify_name_on_connect": True,
    }
    for k, v in tls.items():
        cfg.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
    return cfg


class ZenohTransport:
    """A Zenoh session as a node's link (see the module doc).

    Parameters
    ----------
    config
        A Zenoh config (:func:`loopback_config`, :func:`load_config`).
    faults
        Applied to every published packet (tests).
    congestion
        ``"drop"`` (never block the caller: a vehicle's loop) or ``"block"`` (never drop:
        the learner, and simulated vehicles on a virtual clock).
    express
        Declare the publishers ``express`` (each put written at once, in the caller's
        thread, never batched); the default batches (see the module doc).
    """

    def __init__(
        self,
        config: Any,
        faults: FaultPlan | None = None,
        *,
        congestion: str = "drop",
        express: bool = False,
    ) -> None:
        if congestion not in ("drop", "block"):
            raise InputError("congestion", "'drop' or 'block'", congestion)
        self.congestion = congestion
        self.express = bool(express)
        zenoh = import_zenoh()
        self._z = zenoh
        try:
            self.session = zenoh.open(config)
        except Exception as exc:
            raise InputError(
                "zenoh", "a session that opens (endpoints free and valid)", str(exc)
            ) from None
        self.faults = faults
        self._pubs: dict[str, Any] = {}
        self._subs: list[Any] = []
        self._local: list[Any] = []
        self._lock = threading.Lock()
        self._timers: list[threading.Timer] = []
        self._closed = False
        self.clock: Callable[[], float] = time.time

    def _publisher(self, key: str) -> Any:
        pub = self._pubs.get(key)
        if pub is None:
            z = self._z
            pub = self.session.declare_publisher(
                key,
                congestion_control=z.CongestionControl.DROP
                if self.congestion == "drop"
                else z.CongestionControl.BLOCK,
                priority=z.Priority.REAL_TIME,
                express=self.express,
            )
            self._pubs[key] = pub
        return pub

    def declare(self, keys: Sequence[str]) -> None:
        """Declare publishers up front (matching needs them)."""
        for k in keys:
            self._publisher(k)

    def publish(self, packet: Packet) -> None:
        """Put ``packet`` (through the fault plan)."""
        if self._closed:
            return
        if self.faults is None:
            self._publisher(packet.key).put(packet.payload, attachment=packet.attachment)
            return
        for delay, p in self.faults.apply(packet, self.clock()):
            if delay <= 0:
                self._publisher(p.key).put(p.payload, attachment=p.attachment)
            else:
                t = threading.Timer(delay, self._late_put, (p,))
                t.daemon = True
                self._timers.append(t)
                t.start()

    def _late_put(self, p: Packet) -> None:
        with self._lock:
            if not self._closed:
                self._publisher(p.key).put(p.payload, attachment=p.attachment)

    def subscribe(self, key: str, callback: Callable[[str, bytes, bytes | None], None]) -> None:
        """Call ``callback(key, payload, attachment)`` (in Zenoh's thread) for each sample."""

        def _cb(sample: Any) -> None:
            att = sample.attachment
            callback(
                str(sample.key_expr),
                sample.payload.to_bytes(),
                None if att is None else att.to_bytes(),
            )

        # run in Zenoh's receiving thread (our callback only queues): without it Zenoh
        # runs each subscriber's callbacks in a Python thread of its own, one more
        # thread to wake, and hand the interpreter lock to, per message
        try:
            handler = self._z.handlers.Callback(_cb, indirect=False)
        except (AttributeError, TypeError):  # pragma: no cover - a Zenoh without it
            handler = _cb
        self._subs.append(self.session.declare_subscriber(key, handler))

    def channel(self, key: str, capacity: int = 1 << 16) -> Any:
        """A subscriber of ``key`` (wildcards allowed) whose samples wait in a Zenoh FIFO.

        Its ``recv()`` blocks (without the interpreter lock) and ``try_recv()`` does not:
        the caller's thread takes the messages out itself, and Zenoh's threads never
        run Python for them (with a callback they take the interpreter lock for every
        message, which delays a burst of them: ``benchmarks/results/live/live.md``).
        A full channel makes Zenoh wait (no message is dropped silently): ``capacity``
        is large, the node sheds load long before.
        """
        sub = self.session.declare_subscriber(key, self._z.handlers.FifoChannel(int(capacity)))
        self._subs.append(sub)
        return sub

    def local_publisher(self, key: str) -> Any:
        """A publisher whose puts reach only this session's own subscribers (a doorbell)."""
        z = self._z
        pub = self.session.declare_publisher(
            key,
            congestion_control=z.CongestionControl.DROP,
            allowed_destination=z.Locality.SESSION_LOCAL,
        )
        self._local.append(pub)
        return pub

    def matched(self, key: str) -> bool:
        """Whether a subscriber of ``key`` is connected."""
        try:
            return bool(self._publisher(key).matching_status.matching)
        except Exception:  # pragma: no cover - a closing session
            return False

    def close(self) -> None:
        """Undeclare everything and close the session."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for t in self._timers:
            t.cancel()
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # pragma: no cover
                pass
        for p in [*self._pubs.values(), *self._local]:
            try:
                p.undeclare()
            except Exception:  # pragma: no cover
                pass
        self.session.close()

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
