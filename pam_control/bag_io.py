"""rosbag2 bags through ``rosbags``: writing (for the recorder), reading, and turning a bag of the
loop into the same series the offline simulator produces. No ROS imports.

Bags are rosbag2 directories, metadata version 9, MCAP by default (as Jazzy's ``ros2 bag``) or
sqlite3. A bag cut short (the recorder was SIGKILLed) has no ``metadata.yaml``; its MCAP file is
then read record by record up to the cut, and the reader says so (``BagInfo.recovered``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from pam_control.core.base import stamp_ns
from pam_control.core.config.settings import LOOP_TOPICS


class BagError(ValueError):
    """A bag that cannot be read: missing, empty, foreign or damaged, said in words."""


#: Message types of the loop's topics (rosbags names), by the names the nodes use.
LOOP_TYPES = LOOP_TOPICS


def topic_matches(stored: str, wanted: str) -> bool:
    """Whether a topic stored in a bag is the one asked for. Bags store names fully qualified,
    as rosbag2 does (``/joint_states``, ``/arm/joint_states``); bags of earlier versions of this
    package stored them relative (``joint_states``) and are still read. A relative name asked
    for matches the name itself in any namespace (``joint_states`` matches ``/joint_states``
    and ``/arm/joint_states``); an absolute one matches exactly (or its relative legacy form)."""
    if wanted.startswith('/'):
        return stored == wanted or stored == wanted[1:]
    return stored == wanted or stored.endswith('/' + wanted)


def role(stored: str) -> str:
    """A stored topic's last name segment, which says what it is in the loop (joint_states)."""
    return stored.rsplit('/', 1)[-1]


def _wanted(stored: str, topics: Sequence[str] | None) -> bool:
    return topics is None or any(topic_matches(stored, t) for t in topics)


def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


@dataclass
class QosSpec:
    """The QoS a topic was offered with (written into metadata.yaml for ros2 bag play)."""

    reliable: bool = True
    depth: int = 1000
    transient_local: bool = False

    def to_rosbags(self) -> Any:
        """As a ``rosbags.interfaces.Qos``."""
        from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                        QosReliability, QosTime)
        return Qos(QosHistory.KEEP_LAST, self.depth,
                   QosReliability.RELIABLE if self.reliable else QosReliability.BEST_EFFORT,
                   QosDurability.TRANSIENT_LOCAL if self.transient_local
                   else QosDurability.VOLATILE,
                   QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


class BagWriter:
    """A rosbag2 writer that survives a SIGKILL with at most ``flush_period`` of loss (MCAP).

    Args:
        path: bag directory; must not exist (never overwritten).
        storage: 'mcap' (default) or 'sqlite3'.
        custom_data: strings stored in metadata.yaml (custom_data), e.g. the scenario.

    Raises:
        BagError: the directory exists.
    """

    def __init__(self, path: Path, storage: str = 'mcap',
                 custom_data: dict[str, str] | None = None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        if path.exists():
            raise BagError(f'{path} exists; a bag is never overwritten')
        if storage not in ('mcap', 'sqlite3'):
            raise BagError(f'storage {storage!r} is not one of mcap, sqlite3')
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self.path = path
        self.storage = storage
        self._writer = Writer(path, version=9, storage_plugin=plugin)
        for k, v in (custom_data or {}).items():
            self._writer.set_custom_data(k, v)
        self._writer.open()
        self._typestore = _typestore()
        self._conns: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, msgtype: str, qos: QosSpec | None = None) -> None:
        """Register a topic before writing to it."""
        self._conns[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self._typestore,
            offered_qos_profiles=[(qos or QosSpec()).to_rosbags()])
        self.counts[topic] = 0

    def write(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        """Write one CDR-serialised message, as received."""
        self._writer.write(self._conns[topic], t_ns, data)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Push what is buffered to the file: a SIGKILL then loses only what came after."""
        st = getattr(self._writer, 'storage', None)
        if self.storage == 'mcap' and st is not None and hasattr(st, 'close_chunk'):
            if st.chunk.bio.tell() > 0:
                st.close_chunk()
            st.bio.flush()
        elif st is not None and hasattr(st, 'conn'):
            st.conn.commit()

    def close(self) -> None:
        """Finish the file and write metadata.yaml."""
        self._writer.close()


class Message(NamedTuple):
    """One message read from a bag."""

    topic: str
    msgtype: str
    t_ns: int
    msg: Any


@dataclass
class BagInfo:
    """What a reader found."""

    path: Path
    topics: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    custom_data: dict[str, str] = field(default_factory=dict)
    recovered: str | None = None      # set when metadata.yaml was missing

    def count(self, topic: str) -> int:
        """Messages of the stored topics that match ``topic`` (see :func:`topic_matches`)."""
        return sum(n for t, n in self.counts.items() if topic_matches(t, topic))


def _mcap_file(path: Path) -> Path | None:
    if path.is_file() and path.suffix == '.mcap':
        return path
    files = sorted(path.glob('*.mcap')) if path.is_dir() else []
    return files[0] if files else None


def read_bag(path: Path | str, topics: Sequence[str] | None = None
             ) -> tuple[BagInfo, list[Message]]:
    """Read every message of a bag (optionally only some topics), in time order.

    Raises:
        BagError: no such bag, an empty or foreign directory, a damaged file.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag')
    if path.is_dir() and (path / 'metadata.yaml').exists():
        return _read_rosbags(path, topics)
    mcap = _mcap_file(path)
    if mcap is not None:
        return _read_truncated_mcap(mcap, topics)
    if path.is_dir() and not any(path.iterdir()):
        raise BagError(f'{path}: empty directory, not a bag')
    raise BagError(f'{path}: not a rosbag2 bag (no metadata.yaml and no .mcap file)')


def _read_rosbags(path: Path, topics: Sequence[str] | None) -> tuple[BagInfo, list[Message]]:
    import yaml
    from rosbags.highlevel import AnyReader
    try:
        meta = yaml.safe_load((path / 'metadata.yaml').read_text()) or {}
        custom = dict((meta.get('rosbag2_bagfile_information') or {}).get('custom_data') or {})
        with AnyReader([path], default_typestore=_typestore()) as reader:
            info = BagInfo(path, custom_data=custom)
            conns = [c for c in reader.connections if _wanted(c.topic, topics)]
            for c in conns:
                info.topics[c.topic] = c.msgtype
                info.counts[c.topic] = 0
            out = []
            for conn, t_ns, raw_data in reader.messages(connections=conns):
                out.append(Message(conn.topic, conn.msgtype, t_ns,
                                   reader.deserialize(raw_data, conn.msgtype)))
                info.counts[conn.topic] += 1
            return info, out
    except BagError:
        raise
    except Exception as exc:    # rosbags raises its own errors, and struct/OS errors on damage
        raise BagError(f'{path}: cannot read the bag: {type(exc).__name__}: {exc}') from exc


def _read_truncated_mcap(mcap_path: Path, topics: Sequence[str] | None
                         ) -> tuple[BagInfo, list[Message]]:
    """Read an MCAP file record by record, up to where it was cut."""
    from mcap.records import Channel, Message as McapMessage, Schema
    from mcap.stream_reader import StreamReader
    ts = _typestore()
    info = BagInfo(mcap_path.parent)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    out: list[Message] = []
    why = 'the file ended without a footer'
    try:
        with mcap_path.open('rb') as fh:
            for rec in StreamReader(fh, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ''))
                elif isinstance(rec, McapMessage):
                    topic, msgtype = channels[rec.channel_id]
                    if not _wanted(topic, topics):
                        continue
                    info.topics.setdefault(topic, msgtype)
                    info.counts[topic] = info.counts.get(topic, 0) + 1
                    out.append(Message(topic, msgtype, rec.log_time,
                                       ts.deserialize_cdr(rec.data, msgtype)))
    except Exception as exc:   # the cut: a partial record at the end
        why = f'cut inside a record ({type(exc).__name__})'
    if not out and not channels:
        raise BagError(f'{mcap_path}: not readable as MCAP ({why})')
    out.sort(key=lambda m: m.t_ns)
    info.recovered = (f'{mcap_path.parent} has no metadata.yaml (the recorder did not close '
                      f'it); read {len(out)} messages up to the cut: {why}')
    return info, out


def loop_series(messages: list[Message]) -> dict[str, np.ndarray]:
    """The loop's series, named as the offline simulator's columns, from a recorded bag.

    One row per controller step (each point of each ``controller_state`` message, at header.stamp
    + time_from_start): t is its time; every signal of the controller by name; x1, x2 from the
    joint state with that stamp; y_r from the reference sample with that time when recorded,
    else x1 - e; u_applied[k], the input applied over [t_k, t_k+1), is what the valve applied of
    the command of step k (valve_applied_stamped, paired by the stamp), else the u that the
    controller measured at step k+1 (the last one: the last valve_applied).

    Raises:
        BagError: the bag has no controller_state.
    """
    states = [m for m in messages if role(m.topic) == 'controller_state']
    if not states:
        raise BagError('the bag has no controller_state topic: nothing to report')
    names = list(states[0].msg.joint_names)
    samples: dict[int, list[float]] = {}
    for m in states:
        if list(m.msg.joint_names) == names:
            for s, p in trajectory_points(m.msg):
                samples[s] = list(p.positions)
    stamps = np.array(sorted(samples), dtype=np.int64)
    rows = np.array([samples[int(s)] for s in stamps])
    data: dict[str, np.ndarray] = {'t': stamps * 1e-9}
    for j, n in enumerate(names):
        data[n] = rows[:, j]
    js = {stamp_ns(m.msg.header.stamp): m.msg for m in messages
          if role(m.topic) == 'joint_states'}
    x1 = np.full(len(stamps), np.nan)
    x2 = np.full(len(stamps), np.nan)
    for k, s in enumerate(stamps):
        j = js.get(int(s))
        if j is not None and 'pam_joint' in j.name:
            i = list(j.name).index('pam_joint')
            x1[k], x2[k] = j.position[i], j.velocity[i]
    data['x1'], data['x2'] = x1, x2
    refs = {s: p for m in messages if role(m.topic) == 'reference'
            for s, p in trajectory_points(m.msg)}
    yr = np.full(len(stamps), np.nan)
    yrd = np.full(len(stamps), np.nan)
    yrdd = np.full(len(stamps), np.nan)
    for k, s in enumerate(stamps):
        p = refs.get(int(s))
        if p is not None:
            yr[k], yrd[k], yrdd[k] = p.positions[0], p.velocities[0], p.accelerations[0]
    if 'e' in data:
        yr = np.where(np.isnan(yr), x1 - data['e'], yr)
    data['y_r'], data['y_r_dot'], data['y_r_ddot'] = yr, yrd, yrdd
    applied = [m.msg.data for m in messages if role(m.topic) == 'valve_applied']
    if 'u' in data:
        u = np.empty(len(stamps))
        u[:-1] = data['u'][1:]
        u[-1] = applied[-1] if applied else data['u'][-1]
        # where the plant said which command each applied value answers (its stamp): what the
        # valve applied of the command of step k. In lockstep the same values; in wall mode the
        # controller's u is its estimate, and the plain valve_applied of a period belongs to an
        # earlier command (a loop that never saturated read as 87 % saturated)
        pairs = {stamp_ns(m.msg.header.stamp): m.msg.effort[0] for m in messages
                 if role(m.topic) == 'valve_applied_stamped' and len(m.msg.effort) == 1}
        pairs.pop(0, None)                 # the safe voltage answers no command
        if pairs:
            for k, st in enumerate(stamps):
                val = pairs.get(int(st))
                if val is not None:
                    u[k] = val
        data['u_applied'] = u
    return data


def recorded_span(data: dict[str, np.ndarray]) -> tuple[int, int]:
    """The rows [first, last) of :func:`loop_series` where every topic has data: x1 (the joint
    states), y_r (the reference, or x1 - e) and, when the reference was recorded, its y_r_dot
    finite. A recorder that matched a best-effort
    writer late (seen once: joint_states and the reference 2.2 s after controller_state, under
    discovery's load) leaves NaN there; the report begins where all topics have begun."""
    ok = np.isfinite(data['x1']) & np.isfinite(data['y_r'])
    if np.isfinite(data['y_r_dot']).any():      # the reference recorded: from its first sample
        ok &= np.isfinite(data['y_r_dot'])
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return 0, 0
    return int(idx[0]), int(idx[-1]) + 1


def trajectory_points(msg: Any) -> list[tuple[int, Any]]:
    """A JointTrajectory's points with their absolute times [ns]: stamp + time_from_start."""
    t0 = stamp_ns(msg.header.stamp)
    return [(t0 + stamp_ns(p.time_from_start),
             p) for p in msg.points]


def stored_counts(path: Path | str) -> dict[str, int]:
    """Messages per topic, as a closed bag's metadata.yaml says (no message is read).

    Raises:
        BagError: no metadata.yaml (a bag not closed) or not a rosbag2 one.
    """
    import yaml
    meta_path = Path(path) / 'metadata.yaml'
    try:
        meta = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
        return {str(t['topic_metadata']['name']): int(t['message_count'])
                for t in meta.get('topics_with_message_count') or []}
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise BagError(f'{meta_path}: not a closed rosbag2 bag: {type(exc).__name__}: '
                       f'{exc}') from exc


def describe(info: BagInfo) -> str:
    """One paragraph on a bag: topics, counts, custom data, recovery."""
    lines = [f'{info.path}:']
    for t in sorted(info.topics):
        lines.append(f'  {t} [{info.topics[t]}]: {info.counts.get(t, 0)} messages')
    if info.custom_data:
        lines.append(f'  custom_data: {json.dumps(info.custom_data)[:200]}')
    if info.recovered:
        lines.append(f'  RECOVERED: {info.recovered}')
    return '\n'.join(lines)
