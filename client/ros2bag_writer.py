"""Writes ROS 2 bags (rosbag2: sqlite3 or MCAP storage, CDR messages) from ROS 1 Python messages.

No ROS 2 installation is needed (Debian 12 ships none): the messages are Debian's ROS 1 ones
(python3-sensor-msgs, ...), whose ROS 2 definitions have the same fields except std_msgs/Header
(no seq in ROS 2) and time (builtin_interfaces/Time: int32 sec, uint32 nanosec). They are written
as CDR_LE (XCDR1: the encapsulation header 00 01 00 00, each primitive aligned to its size,
counted from after the header), the way ROS 2's middlewares serialise them, into
`<folder>/<folder name>_0.db3` with rosbag2's tables, or with storage="mcap" into
`<folder>/<folder name>_0.mcap` (profile ros2; Schema, Channel and Message records in chunks of
about 1 MB compressed with the `zstd` or `lz4` command-line tools, or uncompressed, each with its
CRC32, or with compression="unchunked" straight in the data section; no message indexes or summary, which MCAP makes optional; the schemas carry their names,
not their definitions), and `metadata.yaml` beside it. rosbag2's own zstd compression
(compression_mode="message": each message's data a zstd frame; "file": the storage file
compressed whole into NAME_0.db3.zstd) is made with the `zstd` command-line tool.

    with Ros2BagWriter("out_folder", storage="mcap", compression="zstd") as bag:
        bag.write("/points", cloud_msg, rospy.Time(...))
"""

import os
import sqlite3
import struct
import subprocess
import zlib

_PRIMITIVES = {
    "bool": ("<B", 1), "byte": ("<b", 1), "char": ("<B", 1), "int8": ("<b", 1), "uint8": ("<B", 1),
    "int16": ("<h", 2), "uint16": ("<H", 2), "int32": ("<i", 4), "uint32": ("<I", 4),
    "int64": ("<q", 8), "uint64": ("<Q", 8), "float32": ("<f", 4), "float64": ("<d", 8),
}


class _Cdr:
    def __init__(self):
        self.body = bytearray()

    def align(self, size):
        while len(self.body) % size:
            self.body.append(0)

    def primitive(self, kind, value):
        fmt, size = _PRIMITIVES[kind]
        self.align(size)
        self.body += struct.pack(fmt, int(value) if kind == "bool" else value)

    def string(self, text):
        data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
        self.primitive("uint32", len(data) + 1)
        self.body += data + b"\0"

    def value(self, kind, value):
        if kind.endswith("]"):
            base, _, count = kind[:-1].partition("[")
            if count == "":
                self.primitive("uint32", len(value))
            if base in ("uint8", "char") and isinstance(value, (bytes, bytearray)):
                self.body += value
                return
            for element in value:
                self.value(base, element)
        elif kind in _PRIMITIVES:
            self.primitive(kind, value)
        elif kind == "string":
            self.string(value)
        elif kind in ("time", "duration"):
            self.primitive("int32", value.secs)
            self.primitive("uint32", value.nsecs)
        else:
            self.message(value)

    def message(self, msg):
        header = msg._type == "std_msgs/Header"
        for name, kind in zip(msg.__slots__, msg._slot_types):
            if header and name == "seq":
                continue  # ROS 2's std_msgs/Header has no seq
            self.value(kind, getattr(msg, name))


def serialize(msg):
    """The CDR bytes of a ROS 1 Python message as its ROS 2 twin."""
    cdr = _Cdr()
    cdr.message(msg)
    return b"\x00\x01\x00\x00" + bytes(cdr.body)


def ros2_type(msg):
    package, _, name = msg._type.partition("/")
    return package + "/msg/" + name


class _SqliteFile:
    def __init__(self, path):
        self.db = sqlite3.connect(path)
        self.db.executescript(
            "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);"
            "INSERT INTO schema VALUES (3, 'humble');"
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,"
            " serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
            "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,"
            " timestamp INTEGER NOT NULL, data BLOB NOT NULL);"
            "CREATE INDEX timestamp_idx ON messages (timestamp ASC);")

    def add_topic(self, topic_id, name, kind):
        self.db.execute("INSERT INTO topics VALUES (?, ?, ?, 'cdr', '')", (topic_id, name, kind))

    def add_message(self, topic_id, ns, data):
        self.db.execute("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)", (topic_id, ns, data))

    def close(self):
        self.db.commit()
        self.db.close()


def _mcap_string(text):
    data = text.encode("utf-8")
    return struct.pack("<I", len(data)) + data


def _mcap_record(opcode, content):
    return struct.pack("<BQ", opcode, len(content)) + content


class _McapFile:
    CHUNK_BYTES = 1 << 20

    def __init__(self, path, compression):
        if compression not in ("", "zstd", "lz4", "unchunked"):
            raise SystemExit("ros2bag_writer: MCAP compression must be zstd, lz4, empty or unchunked")
        self.compression = compression
        self.f = open(path, "wb")
        self.f.write(b"\x89MCAP0\r\n")
        self.f.write(_mcap_record(0x01, _mcap_string("ros2") + _mcap_string("mapserver ros2bag_writer")))
        self.chunk = bytearray()
        self.start = self.end = None

    def add_topic(self, topic_id, name, kind):
        # Schema (id, name, encoding, data) and Channel (id, schema id, topic, encoding, metadata).
        if self.compression == "unchunked":
            self.flush()
        self.chunk += _mcap_record(0x03, struct.pack("<H", topic_id) + _mcap_string(kind) + _mcap_string("ros2msg") +
                                   struct.pack("<I", 0))
        metadata = _mcap_string("offered_qos_profiles") + _mcap_string("")
        self.chunk += _mcap_record(0x04, struct.pack("<HH", topic_id, topic_id) + _mcap_string(name) +
                                   _mcap_string("cdr") + struct.pack("<I", len(metadata)) + metadata)

    def add_message(self, topic_id, ns, data):
        self.chunk += _mcap_record(0x05, struct.pack("<HIQQ", topic_id, 0, ns, ns) + data)
        self.start = ns if self.start is None else min(self.start, ns)
        self.end = ns if self.end is None else max(self.end, ns)
        if len(self.chunk) >= self.CHUNK_BYTES or self.compression == "unchunked":
            self.flush()

    def flush(self):
        if not self.chunk:
            return
        records = bytes(self.chunk)
        if self.compression == "unchunked":  # the records straight into the data section
            self.f.write(records)
            self.chunk = bytearray()
            return
        packed = records
        if self.compression:
            packed = subprocess.run([self.compression, "-q", "-c"], input=records, stdout=subprocess.PIPE,
                                    check=True).stdout
        content = struct.pack("<QQQI", self.start or 0, self.end or 0, len(records), zlib.crc32(records))
        content += _mcap_string(self.compression) + struct.pack("<Q", len(packed)) + packed
        self.f.write(_mcap_record(0x06, content))
        self.chunk = bytearray()
        self.start = self.end = None

    def close(self):
        self.flush()
        self.f.write(_mcap_record(0x0F, struct.pack("<I", 0)))
        self.f.write(_mcap_record(0x02, struct.pack("<QQI", 0, 0, 0)))
        self.f.write(b"\x89MCAP0\r\n")
        self.f.close()


def _zstd(data):
    return subprocess.run(["zstd", "-q", "-c"], input=data, stdout=subprocess.PIPE, check=True).stdout


class Ros2BagWriter:
    def __init__(self, folder, storage="sqlite3", compression="zstd", compression_mode=""):
        if compression_mode not in ("", "message", "file"):
            raise SystemExit("ros2bag_writer: compression_mode must be message, file or empty")
        self.compression_mode = compression_mode
        if os.path.exists(folder) and os.listdir(folder):
            raise SystemExit("ros2bag_writer: " + folder + " exists and is not empty")
        os.makedirs(folder, exist_ok=True)
        self.folder = folder
        self.storage = storage
        base = os.path.basename(os.path.normpath(folder))
        if storage == "sqlite3":
            self.file = base + "_0.db3"
            self.out = _SqliteFile(os.path.join(folder, self.file))
        elif storage == "mcap":
            self.file = base + "_0.mcap"
            self.out = _McapFile(os.path.join(folder, self.file), compression)
        else:
            raise SystemExit("ros2bag_writer: storage must be sqlite3 or mcap")
        self.topics = {}  # name -> [id, type, count]
        self.first_ns = None
        self.last_ns = None

    def write(self, topic, msg, stamp):
        if topic not in self.topics:
            self.topics[topic] = [len(self.topics) + 1, ros2_type(msg), 0]
            self.out.add_topic(self.topics[topic][0], topic, self.topics[topic][1])
        entry = self.topics[topic]
        if entry[1] != ros2_type(msg):
            raise SystemExit("ros2bag_writer: %s is a %s topic, not %s" % (topic, entry[1], ros2_type(msg)))
        entry[2] += 1
        ns = stamp.to_nsec()
        self.first_ns = ns if self.first_ns is None else min(self.first_ns, ns)
        self.last_ns = ns if self.last_ns is None else max(self.last_ns, ns)
        data = serialize(msg)
        self.out.add_message(entry[0], ns, _zstd(data) if self.compression_mode == "message" else data)

    def close(self):
        self.out.close()
        if self.compression_mode == "file":
            path = os.path.join(self.folder, self.file)
            with open(path, "rb") as f:
                packed = _zstd(f.read())
            with open(path + ".zstd", "wb") as f:
                f.write(packed)
            os.remove(path)
            self.file += ".zstd"
        first = self.first_ns or 0
        duration = (self.last_ns or 0) - first
        count = sum(entry[2] for entry in self.topics.values())
        lines = ["rosbag2_bagfile_information:", "  version: 5", "  storage_identifier: " + self.storage,
                 "  duration:", "    nanoseconds: %d" % duration,
                 "  starting_time:", "    nanoseconds_since_epoch: %d" % first,
                 "  message_count: %d" % count, "  topics_with_message_count:"]
        for name, (_, kind, n) in sorted(self.topics.items()):
            lines += ["    - topic_metadata:", "        name: %s" % name, "        type: %s" % kind,
                      "        serialization_format: cdr", "        offered_qos_profiles: \"\"",
                      "      message_count: %d" % n]
        lines += ["  compression_format: %s" % ("zstd" if self.compression_mode else "\"\""),
                  "  compression_mode: %s" % (self.compression_mode.upper() or "\"\""), "  relative_file_paths:",
                  "    - %s" % self.file, "  files:", "    - path: %s" % self.file,
                  "      starting_time:", "        nanoseconds_since_epoch: %d" % first,
                  "      duration:", "        nanoseconds: %d" % duration, "      message_count: %d" % count]
        with open(os.path.join(self.folder, "metadata.yaml"), "w") as f:
            f.write("\n".join(lines) + "\n")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
