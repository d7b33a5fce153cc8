"""Checks the 3D scene of a resmon recording with readers independent of resmon: Python's `mcap`
package and `mcap_protobuf`, which decodes each message from the FileDescriptorSet the recording
carries as its schema.

Usage: check_scene.py RUN_DIR. Reads RUN_DIR/run.mcap, RUN_DIR/timeseries.csv and
RUN_DIR/summary.json; prints a JSON report on stdout; exits 1 with the reasons on stderr if a
check fails.

Checks:
- the scene channels exist with Foxglove's schema names and encodings (protobuf, or JSON for the
  metrics) and the resmon JSON channels are still there;
- every tick of timeseries.csv has a scene: its `/scene/robots` poses and the `robot/<i>`
  entities of `/scene/team` are the CSV's x, y, heading (to the CSV's 6 decimals), and `/tf`
  carries the same robot frames;
- the edges drawn at the last tick (in force, assembling and added together) are the run's
  `final_edges`;
- the pies of the sensors last sent (`/scene/sensors`) show each robot's `final_resources`: its
  healthy sensors in the metadata, and as many coloured (not grey) sectors;
- the metrics' λ_min and OHO are the CSV's.
"""

import csv
import json
import math
import sys
from collections import defaultdict

from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


class JsonDecoderFactory(McapDecoderFactory):
    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None

EXPECTED = {
    "/tf": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
    "/scene/team": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
    "/scene/sensors": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
    "/scene/robots": ("foxglove.PosesInFrame", "protobuf", "protobuf"),
    "/scene/drones": ("foxglove.PosesInFrame", "protobuf", "protobuf"),
    "/scene/events": ("foxglove.Log", "protobuf", "protobuf"),
    "/scene/metrics": ("resmon.SceneMetrics", "jsonschema", "json"),
}
RESMON_TOPICS = ["/world/tick", "/world/truth", "/agent/status", "/base/desired_graph", "/base/decision"]
EDGE_ENTITIES = ["edges/in_force", "edges/assembling", "edges/added"]
# The grey of a failed sensor (recorder::scene::FAILED_SENSOR_RGB).
FAILED_RGB = (198, 200, 210)
# The CSV prints positions with 6 decimals and λ_min with 7 significant digits.
POSE_TOL = 1e-6 * 0.5 + 1e-12


def yaw(q):
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def angle_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def main(run_dir):
    failures = []
    with open(f"{run_dir}/summary.json") as f:
        summary = json.load(f)
    rows = defaultdict(dict)
    with open(f"{run_dir}/timeseries.csv") as f:
        for r in csv.DictReader(f):
            rows[int(r["tick"])][int(r["robot"])] = r
    robots = max(max(v) for v in rows.values())

    with open(f"{run_dir}/run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        summ = reader.get_summary()
        channels = {c.topic: c for c in summ.channels.values()}
        for topic, (name, schema_enc, msg_enc) in EXPECTED.items():
            c = channels.get(topic)
            if c is None:
                failures.append(f"no channel {topic}")
                continue
            s = summ.schemas[c.schema_id]
            if (s.name, s.encoding, c.message_encoding) != (name, schema_enc, msg_enc):
                failures.append(f"{topic}: schema {s.name}/{s.encoding}, encoding {c.message_encoding}; expected {name}/{schema_enc}, {msg_enc}")
        for i in range(1, robots + 1):
            for kind in ("estimate", "delta_disk"):
                if f"/scene/robot_{i}/{kind}" not in channels:
                    failures.append(f"no channel /scene/robot_{i}/{kind}")
        for topic in RESMON_TOPICS:
            if topic not in channels:
                failures.append(f"the resmon channel {topic} is gone")

        dt = None
        robots_by_tick, team_by_tick, tf_by_tick, metrics_by_tick = {}, {}, {}, {}
        last_sensors = None
        counts = defaultdict(int)
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=["/scene/robots", "/scene/team", "/scene/sensors", "/tf", "/scene/metrics", "/world/tick"]
        ):
            counts[channel.topic] += 1
            t = message.log_time
            if channel.topic == "/world/tick":
                w = decoded
                if w["tick"] > 0 and dt is None:
                    dt = (t / 1e9) / w["tick"]
                continue
            if channel.topic == "/scene/metrics":
                m = decoded
                metrics_by_tick[m["tick"]] = (t, m)
            elif channel.topic == "/scene/robots":
                robots_by_tick[t] = decoded
            elif channel.topic == "/scene/team":
                team_by_tick[t] = decoded
            elif channel.topic == "/tf":
                tf_by_tick[t] = decoded
            elif channel.topic == "/scene/sensors":
                last_sensors = decoded

    checked = 0
    last_tick = max(rows)
    for tick, by_robot in sorted(rows.items()):
        if tick not in metrics_by_tick:
            failures.append(f"tick {tick}: no /scene/metrics")
            continue
        t, metrics = metrics_by_tick[tick]
        poses = robots_by_tick.get(t)
        team = team_by_tick.get(t)
        tf = tf_by_tick.get(t)
        if poses is None or team is None or tf is None:
            failures.append(f"tick {tick}: missing /scene/robots, /scene/team or /tf at {t} ns")
            continue
        entities = {e.id: e for e in team.entities}
        frames = {x.child_frame_id: x for x in tf.transforms}
        if len(poses.poses) != len(by_robot):
            failures.append(f"tick {tick}: {len(poses.poses)} robot poses, {len(by_robot)} robots in the CSV")
        for k, (robot, r) in enumerate(sorted(by_robot.items())):
            x, y, h = float(r["x"]), float(r["y"]), float(r["heading"])
            p = poses.poses[k] if k < len(poses.poses) else None
            e = entities.get(f"robot/{robot}")
            fr = frames.get(f"robot_{robot}")
            for what, pos, q in [
                ("/scene/robots", p and p.position, p and p.orientation),
                ("robot entity", e and e.cylinders[0].pose.position, e and e.cylinders[0].pose.orientation),
                ("/tf", fr and fr.translation, fr and fr.rotation),
            ]:
                if pos is None:
                    failures.append(f"tick {tick} robot {robot}: no {what}")
                elif abs(pos.x - x) > POSE_TOL or abs(pos.y - y) > POSE_TOL or angle_diff(yaw(q), h) > POSE_TOL * 2:
                    failures.append(f"tick {tick} robot {robot}: {what} ({pos.x}, {pos.y}, {yaw(q)}) != CSV ({x}, {y}, {h})")
            m = next((m for m in metrics["robots"] if m["robot"] == robot), None)
            if m is None or m["lambda_min"] is None:
                failures.append(f"tick {tick} robot {robot}: no metrics")
            else:
                lam = float(r["lambda_min"])
                if abs(m["lambda_min"] - lam) > 1e-6 * max(abs(lam), 1e-300) or int(m["oho"]) != int(r["oho"]):
                    failures.append(f"tick {tick} robot {robot}: metrics λ_min {m['lambda_min']}, OHO {m['oho']} != CSV {lam}, {r['oho']}")
        checked += 1
        if tick == last_tick:
            shown = set()
            for eid in EDGE_ENTITIES:
                e = entities.get(eid)
                if e is None:
                    failures.append(f"last tick: no entity {eid}")
                    continue
                meta = {kv.key: kv.value for kv in e.metadata}
                for part in meta.get("edges", "none").split():
                    if part != "none":
                        i, j = part.strip("()").split(",")
                        shown.add((int(i), int(j)))
                # Two points per edge drawn.
                if len(e.lines[0].points) % 2:
                    failures.append(f"last tick: {eid} has an odd number of points")
            final = {tuple(e) for e in summary["final_edges"]}
            if shown != final:
                failures.append(f"edges shown at the end {sorted(shown)} != final_edges {sorted(final)}")
            final_shown = sorted(shown)

    pies = {e.id: e for e in last_sensors.entities} if last_sensors else {}
    for i, healthy in enumerate(summary["final_resources"], start=1):
        e = pies.get(f"sensors/{i}")
        if e is None:
            failures.append(f"no pie of robot {i} in the last /scene/sensors")
            continue
        meta = {kv.key: kv.value for kv in e.metadata}
        shown = [] if meta.get("healthy_sensors") in (None, "none") else [int(k) for k in meta["healthy_sensors"].split(",")]
        coloured = sum(1 for t in e.triangles if tuple(round(c * 255) for c in (t.color.r, t.color.g, t.color.b)) != FAILED_RGB)
        if shown != sorted(healthy) or coloured != len(healthy):
            failures.append(f"robot {i}: the pie shows sensors {shown} in {coloured} coloured sectors; final_resources {healthy}")

    report = {"ticks_checked": checked, "messages": dict(counts), "final_edges_shown": final_shown if checked else []}
    print(json.dumps(report))
    if failures:
        for f in failures[:30]:
            print(f, file=sys.stderr)
        print(f"{len(failures)} failures", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main(sys.argv[1])
