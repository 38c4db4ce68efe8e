"""What a ROS 2 node on rmw_zenoh (the Zenoh 1.x releases: Jazzy, Kilted, Rolling) expects of a publisher:
the data key, the per-sample attachment, and the graph's liveliness tokens, written from rmw_zenoh's design
document (``docs/design.md`` of ros2/rmw_zenoh; the section named in each docstring).

Data key (design.md, "Topic and Service name mapping to Zenoh key expressions")::

    <domain_id>/<fully qualified topic without its leading '/'>/<DDS type name>/<RIHS01 type hash>
    0/skyherd/robot_3/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0f...6f64

Attachment (design.md, "Publishers"): every sample carries 33 bytes in Zenoh's own serialisation format
(``zenoh.ext.z_serialize``), an rmw_zenoh subscriber drops a sample without one:

======  =====  ======================================================================
offset  bytes  field
======  =====  ======================================================================
0       8      sequence number, int64 little-endian (per publisher, skyherd counts from 0)
8       8      source timestamp, int64 little-endian, ns since the UNIX epoch
16      1      length of the GID: 16 (Zenoh's sequence length, LEB128, one byte here)
17      16     the publisher's GID (16 uint8)
======  =====  ======================================================================

Liveliness tokens (design.md, "Graph Cache")::

    @ros2_lv/<domain_id>/<session_id>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node_name>
    @ros2_lv/<domain_id>/<session_id>/<node_id>/<entity_id>/MP/<enclave>/<namespace>/<node_name>/
        <topic>/<type_name>/<type_hash>/<qos>

where a name is *mangled*: every '/' becomes '%', so the root enclave and the root namespace are both
``%``, namespace ``/skyherd`` is ``%skyherd`` and topic ``/skyherd/robot_0/cmd_vel`` is
``%skyherd%robot_0%cmd_vel``. ``<session_id>`` is the Zenoh session id as Zenoh prints it (lowercase hex).
Node and entity ids are one counter per context in rmw_zenoh; a skyherd process has one node (id 0) whose
publisher is entity 1. ``<qos>`` is rmw_zenoh's compact QoS (``qos_to_keyexpr``)::

    <reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>

with each number the ``rmw_qos_*`` enum value or count, left *empty* where it equals rmw_zenoh's default
(reliable, volatile, keep last, depth 42, infinite deadline / lifespan / lease, automatic liveliness):
reliable, keep last 10 is ``::,10:,:,:,,``.

GID. rmw_zenoh hashes an entity's liveliness key (XXH3-128); skyherd does not carry that hash (it would need
one more dependency) and derives its GID from the same identity instead: the first 16 bytes of
``blake2b(b"<session id>/<entity id>", person=b"skyherd-rmw-gid")``. It is deterministic, different for every
entity of a session and for every session; a subscriber uses the GID only to tell publishers apart (message
info, lost-sample accounting), it never recomputes it.
"""

from __future__ import annotations

import hashlib
import os
import re
import struct
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from skyherd.errors import ConfigurationError, MessageError, TransportError
from skyherd.transport.ros2_topics import check_namespace, check_topic

ADMIN_SPACE = "@ros2_lv"
"""The first chunk of every rmw_zenoh liveliness token (a Zenoh verbatim chunk: ``*`` never matches it)."""
NODE = "NN"
PUBLISHER = "MP"
SUBSCRIPTION = "MS"
GID_SIZE = 16
ATTACHMENT_SIZE = 33
DOMAIN_ID_MAX = 232
"""The largest ROS_DOMAIN_ID skyherd accepts (ROS 2's documented range is 0-232)."""

_ATTACHMENT = struct.Struct("<qqB16s")
_HASH = re.compile(r"RIHS01_[0-9a-f]{64}\Z")
_TYPE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(::[A-Za-z_][A-Za-z0-9_]*)*\Z")
_ZID = re.compile(r"[0-9a-f]{1,32}\Z")
_INT64 = (-(2**63), 2**63 - 1)

# rmw/types.h enum values (rmw_qos_reliability_policy_e, _durability_, _history_)
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2


class Attachment(NamedTuple):
    seq: int
    source_timestamp_ns: int
    gid: bytes


def _int64(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise MessageError(f"rmw_zenoh attachment: {name} must be an integer, got {value!r}")
    if not _INT64[0] <= value <= _INT64[1]:
        raise MessageError(f"rmw_zenoh attachment: {name} {value} does not fit an int64")
    return value


def attachment(seq: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """The 33-byte attachment of one sample (design.md, "Publishers"): seq, source time (ns), GID.

    Both numbers are int64 (a float, NaN or inf is refused with ``MessageError``), ``gid`` exactly 16 bytes.
    """
    _int64("sequence number", seq)
    _int64("source timestamp", source_timestamp_ns)
    if not isinstance(gid, bytes | bytearray) or len(gid) != GID_SIZE:
        size = len(gid) if isinstance(gid, bytes | bytearray) else type(gid).__name__
        raise MessageError(f"rmw_zenoh attachment: a GID is {GID_SIZE} bytes, got {size}")
    return _ATTACHMENT.pack(seq, source_timestamp_ns, GID_SIZE, bytes(gid))


def parse_attachment(data: bytes) -> Attachment:
    """(seq, source timestamp ns, GID) of an attachment; ``MessageError`` if it is not rmw_zenoh's layout."""
    if len(data) != ATTACHMENT_SIZE:
        raise MessageError(f"an rmw_zenoh attachment is {ATTACHMENT_SIZE} bytes, got {len(data)}")
    seq, stamp, n, gid = _ATTACHMENT.unpack(bytes(data))
    if n != GID_SIZE:
        raise MessageError(f"rmw_zenoh attachment: the GID length byte is {n}, not {GID_SIZE}")
    return Attachment(int(seq), int(stamp), bytes(gid))


def domain_id(environ: Mapping[str, str] | None = None) -> int:
    """``ROS_DOMAIN_ID`` (design.md, "Topic and Service name mapping"): 0 when unset or empty, else an
    integer in 0..232; anything else is a ``ConfigurationError`` naming the value."""
    env = os.environ if environ is None else environ
    raw = env.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    try:
        value = int(raw, 10)
    except ValueError:
        raise ConfigurationError(
            f"ROS_DOMAIN_ID={raw!r} is not an integer (ROS 2 domain ids are 0..{DOMAIN_ID_MAX})"
        ) from None
    return check_domain_id(value)


def check_domain_id(value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= DOMAIN_ID_MAX:
        raise ConfigurationError(
            f"ROS_DOMAIN_ID {value!r} is out of range (ROS 2 domain ids are 0..{DOMAIN_ID_MAX})"
        )
    return value


def _check_type(type_name: str, type_hash: str) -> None:
    if not _TYPE.match(type_name):
        raise ConfigurationError(
            f"{type_name!r} is not a DDS type name like geometry_msgs::msg::dds_::Twist_"
        )
    if not _HASH.match(type_hash):
        raise ConfigurationError(f"{type_hash!r} is not a type hash RIHS01_<64 hex digits> (REP 2011)")


def mangle(name: str) -> str:
    """A ROS name as one Zenoh key chunk: every '/' replaced by '%' (design.md, "Graph Cache")."""
    return name.replace("/", "%")


def data_key(topic: str, domain_id: int, type_name: str, type_hash: str) -> str:
    """The key a topic's samples go on (design.md, "Topic and Service name mapping to Zenoh key
    expressions"): ``<domain_id>/<topic without leading '/'>/<type name>/<type hash>``."""
    check_topic(topic)
    check_domain_id(domain_id)
    _check_type(type_name, type_hash)
    return f"{domain_id}/{topic.strip('/')}/{type_name}/{type_hash}"


@dataclass(frozen=True)
class Qos:
    """The QoS a token announces; deadline, lifespan and liveliness are always ROS 2's defaults."""

    reliable: bool = True
    transient_local: bool = False
    keep_all: bool = False
    depth: int = 10

    def __post_init__(self) -> None:
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 0:
            raise ConfigurationError(f"a QoS depth is a non-negative integer, got {self.depth!r}")

    def key(self) -> str:
        """rmw_zenoh's compact form (design.md, "Graph Cache", ``<qos>``; rmw_zenoh's ``qos_to_keyexpr``):
        a field equal to rmw_zenoh's default (reliable, volatile, keep last, depth 42) is left empty."""
        reliability = "" if self.reliable else str(BEST_EFFORT)
        durability = str(TRANSIENT_LOCAL) if self.transient_local else ""
        history = str(KEEP_ALL) if self.keep_all else ""
        depth = "" if self.depth in (0, 42) else str(self.depth)  # rmw_zenoh turns depth 0 into 42
        return f"{reliability}:{durability}:{history},{depth}:,:,:,,"


def _check_node(namespace: str, node_name: str, enclave: str) -> None:
    if namespace != "/":
        if not namespace.startswith("/"):
            raise ConfigurationError(f"a node namespace is absolute ('/' or '/team'), got {namespace!r}")
        check_namespace(namespace)
    check_namespace(node_name)
    if "/" in node_name:
        raise ConfigurationError(f"a node name is one token without '/', got {node_name!r}")
    if enclave != "/":
        check_namespace(enclave)


def _check_ids(zid: str, *ids: int) -> None:
    if not _ZID.match(zid):
        raise ConfigurationError(f"{zid!r} is not a Zenoh session id (up to 32 lowercase hex digits)")
    for i in ids:
        if isinstance(i, bool) or not isinstance(i, int) or i < 0:
            raise ConfigurationError(f"rmw_zenoh node and entity ids are non-negative integers, got {i!r}")


def node_token_key(
    domain_id: int, zid: str, node_id: int, namespace: str, node_name: str, enclave: str = "/"
) -> str:
    """The node's liveliness token (design.md, "Graph Cache", kind ``NN``)::

    @ros2_lv/<domain_id>/<zid>/<node_id>/<node_id>/NN/<mangled enclave>/<mangled namespace>/<node_name>
    """
    check_domain_id(domain_id)
    _check_ids(zid, node_id)
    _check_node(namespace, node_name, enclave)
    node = (mangle(enclave), mangle(namespace), node_name)
    return "/".join((ADMIN_SPACE, str(domain_id), zid, str(node_id), str(node_id), NODE, *node))


def publisher_token_key(
    domain_id: int,
    zid: str,
    node_id: int,
    entity_id: int,
    namespace: str,
    node_name: str,
    topic: str,
    type_name: str,
    type_hash: str,
    qos: Qos | None = None,
    enclave: str = "/",
) -> str:
    """A publisher's liveliness token (design.md, "Graph Cache", kind ``MP``)::

    @ros2_lv/<domain_id>/<zid>/<node_id>/<entity_id>/MP/<enclave>/<namespace>/<node_name>/
        <mangled topic>/<type_name>/<type_hash>/<qos>
    """
    check_domain_id(domain_id)
    _check_ids(zid, node_id, entity_id)
    _check_node(namespace, node_name, enclave)
    check_topic(topic)
    _check_type(type_name, type_hash)
    node = (mangle(enclave), mangle(namespace), node_name)
    what = (mangle(topic), type_name, type_hash, (qos or Qos()).key())
    return "/".join((ADMIN_SPACE, str(domain_id), zid, str(node_id), str(entity_id), PUBLISHER, *node, *what))


def entity_gid(zid: str, entity_id: int) -> bytes:
    """The 16-byte GID skyherd gives entity ``entity_id`` of session ``zid`` (see the module's docstring:
    blake2b of ``"<zid>/<entity id>"``, where rmw_zenoh hashes the token key with XXH3-128)."""
    _check_ids(zid, entity_id)
    return hashlib.blake2b(
        f"{zid}/{entity_id}".encode(), digest_size=GID_SIZE, person=b"skyherd-rmw-gid"
    ).digest()


def session_zid(session: Any) -> str:
    """The Zenoh session's id as rmw_zenoh writes it in tokens (Zenoh's own lowercase-hex rendering)."""
    return str(session.info.zid())


class RosPublisher:
    """One ROS 2 publisher as rmw_zenoh sees it, on a skyherd process's Zenoh session: the node's ``NN``
    token, the publisher's ``MP`` token and a Zenoh publisher on the data key; ``put`` attaches the
    33-byte attachment (design.md, "Publishers") with sequence numbers 0, 1, 2, ... and
    ``time.time_ns()``. ``undeclare`` withdraws the tokens and the publisher."""

    NODE_ID = 0
    ENTITY_ID = 1

    def __init__(
        self,
        session: Any,
        topic: str,
        type_name: str,
        type_hash: str,
        namespace: str,
        node_name: str,
        domain: int | None = None,
        qos: Qos | None = None,
    ) -> None:
        self.domain = domain_id() if domain is None else check_domain_id(domain)
        self.zid = session_zid(session)
        self.key = data_key(topic, self.domain, type_name, type_hash)
        self.node_token_key = node_token_key(self.domain, self.zid, self.NODE_ID, namespace, node_name)
        self.publisher_token_key = publisher_token_key(
            self.domain,
            self.zid,
            self.NODE_ID,
            self.ENTITY_ID,
            namespace,
            node_name,
            topic,
            type_name,
            type_hash,
            qos,
        )
        self.gid = entity_gid(self.zid, self.ENTITY_ID)
        self.seq = 0
        self._lock = threading.Lock()
        self._declared: list[Any] = []
        try:
            liveliness = session.liveliness()
            self._declared.append(liveliness.declare_token(self.node_token_key))
            self._declared.append(liveliness.declare_token(self.publisher_token_key))
            self._pub = session.declare_publisher(self.key)
        except Exception as err:  # noqa: BLE001 - zenoh's error type, re-raised as a TransportError
            self.undeclare()
            raise TransportError(f"could not declare the ROS 2 publisher on {self.key}: {err}") from None
        self._declared.append(self._pub)

    def put(self, payload: bytes) -> Attachment:
        """Publish one serialised message with its attachment; returns the attachment's values."""
        with self._lock:
            att = Attachment(self.seq, time.time_ns(), self.gid)
            self._pub.put(payload, attachment=attachment(*att))
            self.seq += 1
        return att

    def undeclare(self) -> None:
        """Undeclare the publisher, then the publisher's token, then the node's (best effort)."""
        while self._declared:
            thing = self._declared.pop()
            try:
                thing.undeclare()
            except Exception:  # noqa: BLE001 - best-effort cleanup; the session may already be closed
                pass
