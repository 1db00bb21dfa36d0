"""What a Rerun recording holds, as JSON, for the acceptance test of `--rerun`.

Usage: rrd_contents.py FILE.rrd

Prints {"recordings": N, "blueprints": N,
        "entities": {path: {"components": [...], "timelines": [...], "static": bool, "rows": N}},
        "texts": [every TextLog text], "views": [every view class in the blueprints]}.
Reads the file with rerun-sdk's own reader (the version the set-up installs), so what it
lists is what the viewer would load.
"""

import json
import sys

import rerun.experimental as rx


def values(batch, column):
    if column not in batch.schema.names:
        return []
    out = []
    for row in batch.column(column).to_pylist():
        out.extend(row if isinstance(row, list) else [row])
    return [v for v in out if v is not None]


def main(path):
    reader = rx.RrdReader(path)
    recordings, blueprints = reader.recordings(), reader.blueprints()
    entities, texts, views = {}, [], []
    for store in recordings:
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            e = entities.setdefault(
                chunk.entity_path,
                {"components": [], "timelines": [], "static": False, "rows": 0},
            )
            for name in batch.schema.names:
                if ":" in name and name not in e["components"]:
                    e["components"].append(name)
            for t in chunk.timeline_names:
                if t not in e["timelines"]:
                    e["timelines"].append(t)
            e["static"] |= chunk.is_static
            e["rows"] += chunk.num_rows
            texts += values(batch, "TextLog:text")
    for store in blueprints:
        for chunk in reader.stream(store=store):
            views += values(chunk.to_record_batch(), "ViewBlueprint:class_identifier")
    json.dump(
        {
            "recordings": len(recordings),
            "blueprints": len(blueprints),
            "entities": entities,
            "texts": texts,
            "views": views,
        },
        sys.stdout,
        indent=1,
    )


if __name__ == "__main__":
    main(sys.argv[1])
