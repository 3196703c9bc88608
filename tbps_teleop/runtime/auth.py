"""Session keys and message authentication shared by every process.

Every control packet, gizmo target, netem request and telemetry message carries a
16-byte tag in front of its body::

    tag = BLAKE2b-128(key = session key, person = "tbps-teleop-v2",
                      data = domain ‖ 0x00 ‖ body)

``domain`` names the session and the purpose (``"<session>/l2f"``, ``"<session>/f2l"``,
``"<session>/target"``, ``"<session>/netem"``, ``"<session>/telemetry"``), so a tag is
valid for one session, one direction and one kind of message only. A receiver checks the tag before it decodes a
single byte of the body; a packet that fails is dropped and counted (``auth``).

The key is 32 random bytes, written as 64 hex digits. It comes from ``TELEOP_KEY``
(hex) or from a file (``TELEOP_KEY_FILE``, or the path given with ``--key-file``),
never from the command line (which every local user can read in ``ps``). Without a key
a process uses the public all-zero key: the format is the same, but anybody can forge
a tag, so :func:`require_key` lets a process run keyless only on loopback.
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import ipaddress
import json
import os
import secrets
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack

from tbps_teleop.core.config import ConfigError
from tbps_teleop.runtime.link import config_endpoints, zenoh_config

#: Bytes of the tag in front of every authenticated message.
TAG = 16
#: Bytes of a session key.
KEY_BYTES = 32
#: The key of keyless (loopback-only) runs: public, so it authenticates nothing.
PUBLIC_KEY = bytes(KEY_BYTES)
_PERSON = b"tbps-teleop-v2"
#: Environment variables a key is read from (hex key, or a key file's path).
ENV_KEY, ENV_KEY_FILE = "TELEOP_KEY", "TELEOP_KEY_FILE"
#: Environment variable naming this user's session key directory (:func:`key_dir`).
ENV_KEY_DIR = "TELEOP_KEY_DIR"


def key_dir(environ: Mapping[str, str] | None = None) -> Path:
    """This user's session key directory: ``$TELEOP_KEY_DIR``, else
    ``~/.config/teleop/keys``. A key file ``<session>.key`` there is the session's key
    when none is given otherwise (``teleop demo`` puts its per-run key there, so that
    ``teleop status`` and ``teleop netem`` reach the demo with nothing to pass)."""
    env = os.environ if environ is None else environ
    return Path(env[ENV_KEY_DIR]) if env.get(ENV_KEY_DIR) else Path.home() / ".config" / "teleop" / "keys"


def _names_a_key_file(session: str) -> bool:
    """Whether ``<session>.key`` is a file name inside the key directory."""
    return bool(session) and "/" not in session and not session.startswith(".")


def session_key_path(session: str, environ: Mapping[str, str] | None = None) -> Path:
    """Where the key of ``session`` is looked up in :func:`key_dir` (``<session>.key``)."""
    if not _names_a_key_file(session):
        raise ConfigError(f"session {session!r}: cannot name a key file")
    return key_dir(environ) / f"{session}.key"


def store_session_key(session: str, key: bytes, environ: Mapping[str, str] | None = None) -> Path:
    """Write ``key`` as the key of ``session`` in :func:`key_dir` (directory mode 0700,
    file 0600, replacing an older one atomically); returns its path."""
    p = session_key_path(session, environ)
    p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tmp = p.with_name(f".{p.name}.{os.getpid()}")
    tmp.unlink(missing_ok=True)
    write_key_file(tmp, key)
    os.replace(tmp, p)
    return p


def generate_key() -> bytes:
    """A new random session key (32 bytes from the OS's CSPRNG)."""
    return secrets.token_bytes(KEY_BYTES)


def write_key_file(path: str | Path, key: bytes | None = None) -> Path:
    """Write ``key`` (or a new one) as hex to ``path``, readable by its owner only.

    Raises:
        ConfigError: the file exists or cannot be written.
    """
    p = Path(path)
    key = key if key is not None else generate_key()
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise ConfigError(f"{p}: exists; remove it first or choose another path") from None
    except OSError as e:
        raise ConfigError(f"{p}: {e.strerror or e}") from None
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    return p


def parse_key(text: str, source: str) -> bytes:
    """A key from its hex text; ``source`` names where it came from in the error."""
    s = text.strip()
    try:
        key = bytes.fromhex(s)
    except ValueError:
        raise ConfigError(f"{source}: session key must be {2 * KEY_BYTES} hex digits") from None
    if len(key) != KEY_BYTES:
        raise ConfigError(f"{source}: session key must be {2 * KEY_BYTES} hex digits, got {len(s)}")
    if key == PUBLIC_KEY:
        raise ConfigError(f"{source}: the all-zero key is public; make one with `teleop keygen FILE`")
    return key


def load_key(
    key_file: str | Path | None = None, environ: Mapping[str, str] | None = None, session: str | None = None
) -> bytes | None:
    """The session key: from ``key_file``, else ``TELEOP_KEY``, else ``TELEOP_KEY_FILE``,
    else (given ``session``) ``<session>.key`` in :func:`key_dir` if it exists; None if
    none is set.

    Raises:
        ConfigError: unreadable file or malformed key (names the file or variable).
    """
    env = os.environ if environ is None else environ
    path = key_file if key_file is not None else None
    if path is None and env.get(ENV_KEY):
        return parse_key(env[ENV_KEY], ENV_KEY)
    if path is None and env.get(ENV_KEY_FILE):
        path = env[ENV_KEY_FILE]
    if path is None and session is not None and _names_a_key_file(session):
        stored = session_key_path(session, env)
        path = stored if stored.is_file() else None
    if path is None:
        return None
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError(f"key file {p}: {e.strerror or e}") from None
    return parse_key(text, f"key file {p}")


def is_loopback(endpoint: str) -> bool:
    """Whether a zenoh endpoint (``tcp/127.0.0.1:7447``, ``unixsock-stream/…``) stays on
    this host. Host names other than ``localhost`` count as not loopback."""
    proto, _, addr = endpoint.partition("/")
    if proto.startswith("unixsock"):
        return True
    addr = addr.split("#", 1)[0]
    host = addr.rsplit(":", 1)[0] if ":" in addr else addr
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def require_key(key: bytes | None, endpoints: Iterable[str], insecure: bool) -> None:
    """Refuse to run keyless beyond loopback.

    Args:
        key: The session key, or None.
        endpoints: Every listen and connect endpoint of the process.
        insecure: ``--insecure`` was given: run keyless anyway.

    Raises:
        ConfigError: no key, an endpoint beyond loopback, and not ``insecure``; the
            message says how to make a key.
    """
    if key is not None or insecure:
        return
    public = [e for e in endpoints if not is_loopback(e)]
    if public:
        raise ConfigError(
            f"{', '.join(public)} reaches beyond loopback and no session key is set. Make one with "
            f"`teleop keygen lab.key`, copy it to every machine of the session and pass --key-file lab.key "
            f"(or set {ENV_KEY_FILE}); --insecure runs without authentication"
        )


@dataclass(frozen=True)
class Authenticator:
    """Tags and checks the messages of one session.

    Attributes:
        session: The session name (part of every tag's domain).
        key: The 32-byte session key (:data:`PUBLIC_KEY` when keyless).
    """

    session: str
    key: bytes = PUBLIC_KEY
    _prefixes: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)
    # One sealer and one opener per purpose, made on first use: the only code that tags.
    _sealers: dict[str, Callable[[bytes], bytes]] = field(default_factory=dict, init=False, repr=False, compare=False)
    _openers: dict[str, Callable[[bytes], bytes | None]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @property
    def keyed(self) -> bool:
        """True if a secret session key is in use."""
        return self.key != PUBLIC_KEY

    def tag(self, purpose: str, body: bytes) -> bytes:
        """The 16-byte tag of ``body`` for ``purpose`` (``l2f``, ``f2l``, ``target``, ``netem``):
        keyed BLAKE2b of ``session/purpose ‖ 0x00 ‖ body``."""
        return self.seal(purpose, body)[:TAG]

    def _prefix(self, purpose: str) -> Any:
        """The keyed hash of ``purpose``'s domain, made once per purpose (copied per tag)."""
        cache = self._prefixes
        h = cache.get(purpose)
        if h is None:
            h = hashlib.blake2b(digest_size=TAG, key=self.key, person=_PERSON)
            h.update(f"{self.session}/{purpose}".encode())
            h.update(b"\x00")
            cache[purpose] = h
        return h

    def seal(self, purpose: str, body: bytes) -> bytes:
        """``tag ‖ body``."""
        sealer = self._sealers.get(purpose)
        if sealer is None:
            sealer = self._sealers[purpose] = self.sealer(purpose)
        return sealer(body)

    def sealer(self, purpose: str) -> Callable[[bytes], bytes]:
        """:meth:`seal` for one ``purpose``, its keyed hash looked up once: what a sender
        calls for every packet."""
        prefix = self._prefix(purpose)

        def seal(body: bytes) -> bytes:
            h = prefix.copy()
            h.update(body)
            return h.digest() + body

        return seal

    def open(self, purpose: str, data: bytes) -> bytes | None:
        """The body of ``tag ‖ body`` if the tag is right, else None (compared in constant time)."""
        opener = self._openers.get(purpose)
        if opener is None:
            opener = self._openers[purpose] = self.opener(purpose)
        return opener(data)

    def opener(self, purpose: str) -> Callable[[bytes], bytes | None]:
        """:meth:`open` for one ``purpose``, its keyed hash looked up once: what a receiver
        calls for every packet."""
        prefix = self._prefix(purpose)
        compare = hmac.compare_digest

        def open_(data: bytes) -> bytes | None:
            if len(data) < TAG:
                return None
            body = data[TAG:]
            h = prefix.copy()
            h.update(body)
            return body if compare(data[:TAG], h.digest()) else None

        return open_


@dataclass
class ReplayGuard:
    """Refuses replayed control requests (gizmo targets, netem settings).

    A request carries its sender's wall-clock time (``ts``, s since the epoch). It is
    accepted if ``|now − ts| ≤ window`` and its tag was not seen within the window, so
    a captured request cannot be played again later.

    Attributes:
        window: Accepted clock difference and memory of seen tags, s.
    """

    window: float = 30.0
    _seen: OrderedDict[bytes, float] = field(default_factory=OrderedDict, repr=False)

    def check(self, tag: bytes, ts: object, now: float | None = None) -> str | None:
        """None if fresh (and remember it), else why it is refused."""
        now = time.time() if now is None else now
        if isinstance(ts, bool) or not isinstance(ts, (int, float)) or ts != ts:
            return "ts: expected the sender's time, s since the epoch"
        if abs(now - ts) > self.window:
            return f"ts: {ts - now:+.1f} s from this host's clock (more than {self.window:g} s)"
        while self._seen and next(iter(self._seen.values())) < now - self.window:
            self._seen.popitem(last=False)
        if tag in self._seen:
            return "replayed request"
        self._seen[tag] = now
        return None


def seal_request(auth: Authenticator, purpose: str, request: Mapping[str, object]) -> bytes:
    """A tagged JSON control request: ``tag ‖ {"ts": now (s since the epoch), **request}``."""
    return auth.seal(purpose, json.dumps({"ts": time.time(), **request}).encode())


class AuthError(ConfigError):
    """A control request refused by its tag or its freshness (``str()`` starts ``auth:``)."""


def open_request(
    auth: Authenticator,
    purpose: str,
    data: bytes,
    guard: ReplayGuard,
    loads: Callable[[bytes], object] = json.loads,
    max_size: int = 65536,
) -> dict[str, Any]:
    """The request of :func:`seal_request` (or any ``tag ‖ body`` whose body ``loads``
    to a mapping with a ``ts``) if its tag is right and it is fresh.

    Args:
        auth: The session's authenticator.
        purpose: The tag's purpose (``netem``, ``target``).
        data: ``tag ‖ body`` as received.
        guard: Refuses stale and replayed requests.
        loads: Decodes the body (JSON by default).
        max_size: Larger ``data`` is refused unchecked, bytes.

    Raises:
        AuthError: bad tag, stale or replayed.
        ConfigError: a body that does not decode to a mapping.
    """
    body = auth.open(purpose, data) if len(data) <= max_size else None
    if body is None:
        raise AuthError("auth: request not signed with this session's key")
    try:
        req = loads(body)
    except Exception as e:  # any decoder's errors: the body is the sender's, not ours
        raise ConfigError(f"request: cannot decode the body ({type(e).__name__}: {e})") from None
    if not isinstance(req, dict):
        raise ConfigError("request: expected a mapping")
    why = guard.check(data[:TAG], req.get("ts"))
    if why is not None:
        raise AuthError(f"auth: {why}")
    return req


#: Telemetry messages larger than this are dropped unchecked, bytes.
MAX_TELEMETRY = 4 << 20


def open_telemetry(auth: Authenticator, data: bytes) -> dict[str, Any] | None:
    """A telemetry message (``tag ‖ msgpack mapping``, purpose ``telemetry``) if its tag
    is right and its body a mapping with a ``role``, else None (forged, another
    session's or key's, or malformed: the caller counts and drops it)."""
    body = auth.open("telemetry", data) if len(data) <= MAX_TELEMETRY else None
    if body is None:
        return None
    try:
        msg = msgpack.unpackb(body, raw=False)
    except Exception:  # the sender's bytes, whatever they are
        return None
    return msg if isinstance(msg, dict) and isinstance(msg.get("role"), str) else None


def add_key_args(p: argparse.ArgumentParser) -> None:
    """``--key-file`` and ``--insecure``, shared by every process that sends or checks tags."""
    p.add_argument(
        "--key-file",
        metavar="FILE",
        help=f"session key file (make one with `teleop keygen FILE`; or set {ENV_KEY_FILE})",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="allow endpoints beyond loopback without a session key (no authentication)",
    )


def session_auth(args: argparse.Namespace, session: str, endpoints: Sequence[str]) -> Authenticator:
    """The session's :class:`Authenticator` from ``--key-file``, the environment or the
    user's key directory (:func:`load_key`).

    ``endpoints`` are the process's explicit ones; those of a ``--zenoh-config`` file
    count too. Raises :class:`ConfigError` to run keyless beyond loopback without
    ``--insecure``, or for a bad key or zenoh file.
    """
    eps = list(endpoints)
    if getattr(args, "zenoh_config", None) is not None:
        eps += config_endpoints(zenoh_config((), (), args.zenoh_config))
    key = load_key(getattr(args, "key_file", None), session=session)
    require_key(key, eps, bool(getattr(args, "insecure", False)))
    return Authenticator(session) if key is None else Authenticator(session, key)
