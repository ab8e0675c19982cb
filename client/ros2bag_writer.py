"""Writes ROS 2 bags (rosbag2, sqlite3 storage, CDR messages) from ROS 1 Python messages.

No ROS 2 installation is needed (Debian 12 ships none): the messages are Debian's ROS 1 ones
(python3-sensor-msgs, ...), whose ROS 2 definitions have the same fields except std_msgs/Header
(no seq in ROS 2) and time (builtin_interfaces/Time: int32 sec, uint32 nanosec). They are written
as CDR_LE (XCDR1: the encapsulation header 00 01 00 00, each primitive aligned to its size,
counted from after the header), the way ROS 2's middlewares serialise them, into
`<folder>/<folder name>_0.db3` with rosbag2's tables, and `metadata.yaml` beside it.

    with Ros2BagWriter("out_folder") as bag:
        bag.write("/points", cloud_msg, rospy.Time(...))
"""

import os
import sqlite3
import struct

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


class Ros2BagWriter:
    def __init__(self, folder):
        if os.path.exists(folder) and os.listdir(folder):
            raise SystemExit("ros2bag_writer: " + folder + " exists and is not empty")
        os.makedirs(folder, exist_ok=True)
        self.folder = folder
        self.file = os.path.basename(os.path.normpath(folder)) + "_0.db3"
        self.db = sqlite3.connect(os.path.join(folder, self.file))
        self.db.executescript(
            "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);"
            "INSERT INTO schema VALUES (3, 'humble');"
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,"
            " serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
            "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,"
            " timestamp INTEGER NOT NULL, data BLOB NOT NULL);"
            "CREATE INDEX timestamp_idx ON messages (timestamp ASC);")
        self.topics = {}  # name -> [id, type, count]
        self.first_ns = None
        self.last_ns = None

    def write(self, topic, msg, stamp):
        if topic not in self.topics:
            self.topics[topic] = [len(self.topics) + 1, ros2_type(msg), 0]
            self.db.execute("INSERT INTO topics VALUES (?, ?, ?, 'cdr', '')",
                            (self.topics[topic][0], topic, self.topics[topic][1]))
        entry = self.topics[topic]
        if entry[1] != ros2_type(msg):
            raise SystemExit("ros2bag_writer: %s is a %s topic, not %s" % (topic, entry[1], ros2_type(msg)))
        entry[2] += 1
        ns = stamp.to_nsec()
        self.first_ns = ns if self.first_ns is None else min(self.first_ns, ns)
        self.last_ns = ns if self.last_ns is None else max(self.last_ns, ns)
        self.db.execute("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
                        (entry[0], ns, serialize(msg)))

    def close(self):
        self.db.commit()
        self.db.close()
        first = self.first_ns or 0
        duration = (self.last_ns or 0) - first
        count = sum(entry[2] for entry in self.topics.values())
        lines = ["rosbag2_bagfile_information:", "  version: 5", "  storage_identifier: sqlite3",
                 "  duration:", "    nanoseconds: %d" % duration,
                 "  starting_time:", "    nanoseconds_since_epoch: %d" % first,
                 "  message_count: %d" % count, "  topics_with_message_count:"]
        for name, (_, kind, n) in sorted(self.topics.items()):
            lines += ["    - topic_metadata:", "        name: %s" % name, "        type: %s" % kind,
                      "        serialization_format: cdr", "        offered_qos_profiles: \"\"",
                      "      message_count: %d" % n]
        lines += ["  compression_format: \"\"", "  compression_mode: \"\"", "  relative_file_paths:",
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
