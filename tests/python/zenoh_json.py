"""Reads tapmap's queryables as JSON with PyPI's `eclipse-zenoh` (a client tapmap did not write).

    python3 tests/python/zenoh_json.py ENDPOINT KEY [KEY...]

Opens a client session to ENDPOINT (multicast scouting off), sends `KEY?format=json` to each key
and prints one JSON object: for each key, the replies' JSON values and encodings, or the error
replies' text.
"""

import json
import sys

import zenoh


def main(endpoint, keys):
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    answers = {}
    with zenoh.open(config) as session:
        for key in keys:
            replies = []
            for reply in session.get(f"{key}?format=json", timeout=10.0):
                if reply.ok is not None:
                    replies.append(
                        {
                            "key": str(reply.ok.key_expr),
                            "encoding": str(reply.ok.encoding),
                            "value": json.loads(reply.ok.payload.to_bytes()),
                        }
                    )
                else:
                    replies.append({"error": reply.err.payload.to_string()})
            answers[key] = replies
    print(json.dumps(answers))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
