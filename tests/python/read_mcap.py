"""Summarise an MCAP file with PyPI's `mcap` package (a reader independent of tapmap's writer).

    python3 tests/python/read_mcap.py RUN/mission.mcap

Prints one JSON object: the channels (topic, message encoding, schema name and encoding,
message count, first and last log time in ns, whether log times never go backwards), the
recording's metadata, the last /mission/progress message (JSON channels are decoded), and the
log times of the /taps messages.
"""

import json
import sys

from mcap.reader import make_reader


def main(path):
    channels = {}
    progress_last = None
    tap_times = []
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            entry = channels.setdefault(
                channel.topic,
                {
                    "message_encoding": channel.message_encoding,
                    "schema_name": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "schema_bytes": len(schema.data) if schema else 0,
                    "count": 0,
                    "first_log_time_ns": message.log_time,
                    "last_log_time_ns": message.log_time,
                    "monotonic": True,
                },
            )
            entry["count"] += 1
            if message.log_time < entry["last_log_time_ns"]:
                entry["monotonic"] = False
            entry["last_log_time_ns"] = max(entry["last_log_time_ns"], message.log_time)
            if channel.topic == "/mission/progress":
                progress_last = json.loads(message.data)
            if channel.topic == "/taps":
                tap_times.append(message.log_time)
    statistics = summary.statistics if summary else None
    print(
        json.dumps(
            {
                "channels": channels,
                "metadata": metadata,
                "message_count": statistics.message_count if statistics else None,
                "progress_last": progress_last,
                "tap_log_times_ns": tap_times,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
