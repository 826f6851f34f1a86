"""`pillars record OUT.mcap [KEY...]`: every Table 1 key (or a selection) into one MCAP file.

File layout (MCAP, https://mcap.dev; Foxglove and the `mcap` tools open it):
* one channel per key, topic = the Zenoh key (`<namespace>/<name>`), message encoding "msgpack": each
  message's data is the payload exactly as it was on the wire;
* each channel's schema is the key's JSON Schema (common.schema.topic_schema, schema encoding "jsonschema");
* log_time = when the recorder received the message, publish_time = the message's header.stamp, sequence =
  header.seq; times in nanoseconds of wall time (metadata "pillars.recording" log_time "wall"): wall =
  clock.epoch + t / clock.rate for pipeline time t (metadata "pillars.clock"), so that viewers show when the
  run happened; `read_recording` gives pipeline seconds back (FileTimes; older files stored pipeline time);
* metadata "pillars.config" {"yaml": the pipeline configuration}, "pillars.clock" {rate, epoch, mode},
  "pillars.recording" {namespace, keys, started (wall time)}; the configuration also as attachment
  "pillars.config.yaml", so the recording says how it was produced.
* diagnostics: each process's Rate-loop counters (<namespace>/@stats/<process>, docs/wire-format.md), one
  channel per process, metadata {"kind": "diagnostics"}, no schema; not Table 1, so `read_recording` keeps
  them apart (`Recording.stats`: the newest body per process) and replay never sees them.  On stop the
  recorder waits up to `final_wait` s for the final counters of every process it heard from;
* Chunked (zstd) with chunks closed at least every `flush_every` seconds and written straight to the file,
  so a recorder killed with -9 loses at most its last chunk; `read_recording` reads such a file up to its
  last complete chunk (it has no summary section: it is read as a stream).
"""
from __future__ import annotations

import json
import logging
import queue
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from common.clock import STATS_KEY, Clock, in_order
from common.schema import topic_schema
from common.topics import TOPICS, topic
from pillars.system.access import OBSERVER

log = logging.getLogger("pillars.record")

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "msgpack"
CONFIG_METADATA = "pillars.config"
CLOCK_METADATA = "pillars.clock"
RECORDING_METADATA = "pillars.recording"
CONFIG_ATTACHMENT = "pillars.config.yaml"
DEFAULT_CHUNK_SIZE = 256 * 1024        # bytes of uncompressed messages per chunk
DEFAULT_FLUSH_EVERY = 1.0              # wall seconds: a kill -9 loses at most this much
DIAGNOSTICS = "diagnostics"            # channel metadata "kind" of the @stats channels


def ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


@dataclass(frozen=True)
class FileTimes:
    """Pipeline seconds <-> the file's nanoseconds.  A recording with metadata pillars.recording log_time "wall"
    stores wall time (epoch + t / rate, so that viewers show when the run happened, not 1970); older ones the
    pipeline time itself."""
    wall: bool = False
    rate: float = 1.0
    epoch_ns: int = 0

    @classmethod
    def of(cls, metadata: dict) -> "FileTimes":
        """The convention a recording's file times follow (its metadata)."""
        if metadata.get(RECORDING_METADATA, {}).get("log_time") != "wall":
            return cls()
        return cls.wall_of(metadata)

    @classmethod
    def wall_of(cls, metadata: dict) -> "FileTimes":
        """Wall time from the recording's clock metadata, whatever its files store."""
        clock = metadata.get(CLOCK_METADATA, {})
        return cls(True, float(clock.get("rate", "1.0")), int(round(float(clock.get("epoch", "0.0")) * 1e9)))

    def to_ns(self, t: float) -> int:
        return self.epoch_ns + ns(t / self.rate) if self.wall else ns(t)

    def from_ns(self, n: int) -> float:
        return (n - self.epoch_ns) / 1e9 * self.rate if self.wall else n / 1e9


class _DirectFile:
    """Write-through file for mcap.Writer: each write goes straight to the OS (no user-space buffer a
    kill -9 would lose).  Not a RawIOBase, so the writer does not wrap it in a BufferedWriter."""

    def __init__(self, path: Path):
        self._f = open(path, "wb", buffering=0)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while len(view):
            n = self._f.write(view)
            view = view[n:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._f.close()


class Recorder:
    """Subscribes to the selected keys and writes them to `path` (see the module docstring).

    `session`: an open Zenoh session (kept open by the caller); `clock`: the pipeline clock of the run."""

    def __init__(self, session, path: str | Path, namespace: str, clock: Clock, names=None,
                 config_yaml: str = "", chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_every: float = DEFAULT_FLUSH_EVERY, diagnostics: bool = True):
        self.path = Path(path)
        self.names = list(names) if names else list(TOPICS)
        for n in self.names:
            topic(n)                                     # unknown key -> KeyError naming the known ones
        self.namespace, self.clock, self.flush_every = namespace, clock, flush_every
        self.counts: dict[str, int] = {n: 0 for n in self.names}
        self.bytes = 0
        self._q: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _DirectFile(self.path)
        self._w = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="pillars-record")
        self._channels: dict[str, int] = {}
        for n in self.names:
            t = TOPICS[n]
            sid = self._w.register_schema(name=f"pillars.{t.model.__name__}", encoding=SCHEMA_ENCODING,
                                          data=json.dumps(topic_schema(n, namespace), sort_keys=True).encode())
            self._channels[n] = self._w.register_channel(
                topic=t.key(namespace), message_encoding=MESSAGE_ENCODING, schema_id=sid,
                metadata={"table1": str(t.n), "name": n, "publisher": t.publisher})
        cr = clock
        self._w.add_metadata(CLOCK_METADATA, {"rate": repr(cr.rate), "epoch": repr(getattr(cr, "epoch", 0.0)),
                                              "mode": cr.mode})
        self._w.add_metadata(RECORDING_METADATA, {"namespace": namespace, "keys": ",".join(self.names),
                                                  "started": repr(time.time()), "log_time": "wall"})
        self._times = FileTimes(True, float(cr.rate), int(round(float(getattr(cr, "epoch", 0.0)) * 1e9)))
        if config_yaml:
            self._w.add_metadata(CONFIG_METADATA, {"yaml": config_yaml})
            now = time.time_ns()
            self._w.add_attachment(create_time=now, log_time=now, name=CONFIG_ATTACHMENT,
                                   media_type="application/yaml", data=config_yaml.encode())
        self._w.flush()
        # in_order: arrival times taken on Zenoh's receiving thread, in arrival order across keys
        self._subs = [session.declare_subscriber(TOPICS[n].key(namespace), in_order(self._receiver(n)))
                      for n in self.names]
        self._stats_final: dict[str, bool] = {}          # process -> its final @stats arrived
        self._stats_lock = threading.Lock()
        if diagnostics:
            self._subs.append(session.declare_subscriber(f"{namespace}/{STATS_KEY}/*", in_order(self._on_stats)))
        self._thread = threading.Thread(target=self._write_loop, name="recorder", daemon=True)
        self._thread.start()

    def _receiver(self, name: str):
        def on_sample(sample) -> None:
            t = self.clock.now()                       # first thing: the time it arrived
            self._q.put((name, t, sample.payload.to_bytes()))
        return on_sample

    def _on_stats(self, sample) -> None:
        t = self.clock.now()
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        try:
            final = bool(msgpack.unpackb(data).get("final"))
        except Exception:
            final = False
        with self._stats_lock:
            self._stats_final[key.rsplit("/", 1)[-1]] = final
        self._q.put((key, t, data))

    def _stats_channel(self, key: str) -> int:
        if key not in self._channels:
            self._channels[key] = self._w.register_channel(
                topic=key, message_encoding=MESSAGE_ENCODING, schema_id=0,
                metadata={"kind": DIAGNOSTICS, "name": key.split("/", 1)[-1]})
        return self._channels[key]

    def _write_loop(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self._q.get(timeout=0.1)
            except queue.Empty:
                item = None
            if item is not None:
                name, t, data = item
                if name in self.counts:
                    stamp, seq = _stamp_seq(data)
                    ft = self._times
                    self._w.add_message(channel_id=self._channels[name], log_time=ft.to_ns(t), data=data,
                                        publish_time=ft.to_ns(stamp if stamp is not None else t), sequence=seq)
                    self.counts[name] += 1
                else:                                  # a diagnostics key (@stats/<process>)
                    self._w.add_message(channel_id=self._stats_channel(name), log_time=self._times.to_ns(t),
                                        data=data, publish_time=self._times.to_ns(t), sequence=0)
                self.bytes += len(data)
            if time.monotonic() - last_flush >= self.flush_every:
                self._w.flush()                        # close the chunk: on disk from now on
                last_flush = time.monotonic()
            if item is None and self._stop.is_set():
                return

    def close(self, final_wait: float = 0.0) -> None:
        """Stop recording, write the summary section and close the file.  final_wait: wall seconds to wait,
        first, for the final @stats of every process heard from (processes stopping just before)."""
        deadline = time.monotonic() + final_wait
        while time.monotonic() < deadline:
            with self._stats_lock:
                if all(self._stats_final.values()):
                    break
            time.sleep(0.02)
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self._stop.set()
        self._thread.join(timeout=30)
        self._w.finish()
        self._file.close()

    def summary(self) -> str:
        total = sum(self.counts.values())
        per = ", ".join(f"{k} {v}" for k, v in self.counts.items() if v)
        return f"{self.path}: {total} messages ({per}), {self.path.stat().st_size / 1e6:.2f} MB"


def _stamp_seq(data: bytes) -> tuple[float | None, int]:
    try:
        h = msgpack.unpackb(data, raw=False)["header"]
        return float(h["stamp"]), max(0, int(h["seq"])) & 0xFFFFFFFF
    except Exception:                                   # recorded as received, even if malformed
        return None, 0


# ---- reading -----------------------------------------------------------------------------------------------
@dataclass
class Recorded:
    name: str              # Table 1 name
    key: str               # Zenoh key
    log_time: float        # pipeline seconds when the recorder received it
    data: bytes            # the payload as on the wire
    _decoded: dict | None = field(default=None, repr=False)

    @property
    def msg(self) -> dict:
        """The payload as a plain msgpack map (cached)."""
        if self._decoded is None:
            self._decoded = msgpack.unpackb(self.data, raw=False)
        return self._decoded


@dataclass
class Recording:
    path: Path
    messages: list[Recorded]                 # in file order (= arrival order at the recorder)
    metadata: dict[str, dict[str, str]]
    schemas: dict[str, dict]                 # name -> JSON Schema
    attachments: dict[str, bytes]
    complete: bool                           # False: no footer (recorder killed); read to the last chunk
    stats: dict[str, dict] = field(default_factory=dict)   # process -> newest @stats body (diagnostics)

    @property
    def config_yaml(self) -> str:
        return self.metadata.get(CONFIG_METADATA, {}).get("yaml", "")

    @property
    def namespace(self) -> str:
        return self.metadata.get(RECORDING_METADATA, {}).get("namespace", "loomo")

    @property
    def clock_rate(self) -> float:
        return float(self.metadata.get(CLOCK_METADATA, {}).get("rate", "1.0"))

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.messages:
            out[r.name] = out.get(r.name, 0) + 1
        return out

    def of(self, name: str) -> list[Recorded]:
        return [r for r in self.messages if r.name == name]


def read_recording(path: str | Path) -> Recording:
    """Read every message, schema and metadata record; a file cut short (kill -9) is read up to its last
    complete chunk and marked `complete=False`."""
    path = Path(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Recorded] = []
    stats: dict[str, dict] = {}
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    complete = False
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        continue
                    if ch.metadata.get("kind") == DIAGNOSTICS:
                        try:
                            stats[ch.topic.rsplit("/", 1)[-1]] = msgpack.unpackb(rec.data, raw=False)
                        except Exception:
                            pass
                        continue
                    name = ch.metadata.get("name") or ch.topic.rsplit("/", 1)[-1]
                    messages.append(Recorded(name, ch.topic, rec.log_time, rec.data))   # ns until the end
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    attachments[rec.name] = rec.data
            complete = True
        except (McapError, struct.error, EOFError, ValueError) as e:
            # a recorder killed mid-write: everything up to the last complete chunk is kept
            log.warning("%s: incomplete recording, read up to its last complete chunk (%s: %s)",
                        path, type(e).__name__, e)
        except Exception as e:                  # e.g. a zstd error in a half-written chunk
            log.warning("%s: incomplete recording (%s: %s)", path, type(e).__name__, e)
    ft = FileTimes.of(metadata)
    for r in messages:
        r.log_time = ft.from_ns(r.log_time)
    named = {}
    for ch in channels.values():
        if ch.metadata.get("kind") == DIAGNOSTICS:
            continue
        s = schemas.get(ch.schema_id)
        if s is not None:
            named[ch.metadata.get("name") or ch.topic.rsplit("/", 1)[-1]] = json.loads(s.data)
    return Recording(path, messages, metadata, named, attachments, complete, stats)


# ---- CLI ---------------------------------------------------------------------------------------------------
def _cmd_record(a) -> int:

    from common.bus import Bus, open_client
    from common.config import dump_config
    from common.runtime import install_stop_handlers, resolve_config, resolve_endpoint, setup_logging

    setup_logging("INFO")
    cfg = resolve_config(a.config)
    endpoint = resolve_endpoint(a.connect, cfg)
    try:
        names = [n.rsplit("/", 1)[-1] for n in a.keys] or None
        for n in names or ():
            topic(n)
    except KeyError as e:
        print(f"pillars record: {e.args[0]}")
        return 2
    clock = Clock.from_config(cfg.clock)
    try:
        bus = Bus(open_client(endpoint, OBSERVER), cfg.namespace, "pillars_record", clock)
    except ConnectionError as e:
        print(f"pillars record: {e}")
        return 3
    stop = threading.Event()
    install_stop_handlers(stop, grace=60.0)      # closing the file waits for the final @stats, then writes it
    rec = Recorder(bus.session, a.out, cfg.namespace, clock, names, dump_config(cfg),
                   chunk_size=a.chunk_size, flush_every=a.flush_every)
    print(f"{READY_LINE}{', '.join(rec.names)} from {endpoint} -> {a.out}; Ctrl-C stops", flush=True)
    stop.wait(a.duration if a.duration else None)
    rec.close(final_wait=a.final_stats_wait)
    bus.close()
    print(rec.summary(), flush=True)
    return 0


READY_LINE = "pillars record: "      # printed once the subscriptions are declared


def _add_arguments(p) -> None:
    p.add_argument("out", help="output file, e.g. run.mcap")
    p.add_argument("keys", nargs="*", help="Table 1 names or keys to record (default: all)")
    from common.runtime import add_deployment_arguments
    add_deployment_arguments(p)      # the configuration of the running pipeline is stored in the file
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many wall seconds (0: Ctrl-C)")
    p.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE, help="bytes per MCAP chunk")
    p.add_argument("--flush-every", type=float, default=DEFAULT_FLUSH_EVERY,
                   help="close a chunk at least this often [s] (what a kill -9 can lose)")
    p.add_argument("--final-stats-wait", type=float, default=0.0,
                   help="on stop, wait up to this many s for the final @stats of every process (pillars run: 2)")
    p.set_defaults(fn=_cmd_record)


def register(sub) -> None:
    _add_arguments(sub.add_parser("record", help="record Table 1 keys into an MCAP file (schemas and config "
                                                 "embedded)"))


def main(argv: list[str] | None = None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m pillars.system.record", description="pillars record")
    _add_arguments(p)
    a = p.parse_args(argv)
    return a.fn(a)


if __name__ == "__main__":
    raise SystemExit(main())


def trim(src: str | Path, dst: str | Path, start: float | None = None, end: float | None = None,
         names=None) -> int:
    """Copy the messages of `src` with start <= log_time <= end (pipeline s; None: open) and the given
    Table 1 names into a new recording `dst`, metadata and attachments kept; returns the message count."""
    rec = read_recording(src)
    keep = [r for r in rec.messages if (names is None or r.name in names)
            and (start is None or r.log_time >= start) and (end is None or r.log_time <= end)]
    f = _DirectFile(Path(dst))
    w = Writer(f, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD)
    w.start(profile="", library="pillars-record")
    ids: dict[str, int] = {}
    for name in dict.fromkeys(r.name for r in keep):
        t = TOPICS[name]
        sid = w.register_schema(name=f"pillars.{t.model.__name__}", encoding=SCHEMA_ENCODING,
                                data=json.dumps(rec.schemas.get(name) or topic_schema(name, rec.namespace),
                                                sort_keys=True).encode())
        ids[name] = w.register_channel(topic=t.key(rec.namespace), message_encoding=MESSAGE_ENCODING,
                                       schema_id=sid, metadata={"table1": str(t.n), "name": name,
                                                                "publisher": t.publisher})
    for mname, md in rec.metadata.items():
        if mname == RECORDING_METADATA:
            md = dict(md, keys=",".join(ids))
        w.add_metadata(mname, md)
    for aname, data in rec.attachments.items():
        now = time.time_ns()
        w.add_attachment(create_time=now, log_time=now, name=aname, media_type="application/yaml", data=data)
    ft = FileTimes.of(rec.metadata)                  # the metadata are copied: the same convention
    for r in keep:
        stamp, seq = _stamp_seq(r.data)
        w.add_message(channel_id=ids[r.name], log_time=ft.to_ns(r.log_time), data=r.data,
                      publish_time=ft.to_ns(stamp if stamp is not None else r.log_time), sequence=seq)
    w.finish()
    f.close()
    return len(keep)
