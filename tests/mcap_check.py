"""An independent reader of rally episode logs: the Python `mcap` package from PyPI.

Run by .ci/run on logs the release binary just recorded, with what the recording was asked for:

    python tests/mcap_check.py --steps 200 --agents 8 --scene-every 5 --decision-interval 50 FILE...

For every file it checks, without any rally code:
- the topic counts, from the file's summary and from reading every message, against the run's
  parameters, and the schema names and encodings (`/scene` is `foxglove.SceneUpdate`, protobuf);
- every `/scene` message decodes with the FileDescriptorSet the file carries (mcap-protobuf-support)
  into a SceneUpdate whose entities are in frame `world`, with one `uav/I` per UAV;
- every JSON message validates against the JSON Schema the file carries (jsonschema);
- the episode's recorded return equals the per-step rewards of `/state` added up as the run's
  `reward.episode_return` says (from the `/episode` start message's config): "window-mean" sums
  each decision window's mean step (the window's sum times 1 / its length), "step-sum" every
  step; in step order (Python floats are IEEE doubles, so the result is exact as in rally).

The last line is `mcap_check: N passed, M failed`; the exit code is 1 if anything failed.
"""

import argparse
import json
import sys

import jsonschema
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def check_file(path, args, report):
    """Checks one log; `report(ok, what)` records each check."""
    rounds = -(-args.steps // args.decision_interval)
    scenes = sum(1 for s in range(args.steps + 1) if s % args.scene_every == 0 or s == args.steps)
    expected = {"/episode": 2, "/scene": scenes, "/state": args.steps, "/decision": args.agents * rounds}
    with open(path, "rb") as f:
        reader = make_reader(f)
        protobuf = DecoderFactory()
        summary = reader.get_summary()
        by_topic = {c.topic: c for c in summary.channels.values()}
        counted = {by_topic_id.topic: summary.statistics.channel_message_counts.get(cid, 0)
                   for cid, by_topic_id in summary.channels.items()}
        report(counted == expected, f"{path}: summary counts {counted} == {expected}")
        schemas = {t: summary.schemas[c.schema_id] for t, c in by_topic.items()}
        scene = schemas.get("/scene")
        report(scene is not None and scene.name == "foxglove.SceneUpdate" and scene.encoding == "protobuf"
               and by_topic["/scene"].message_encoding == "protobuf",
               f"{path}: /scene carries the foxglove.SceneUpdate protobuf schema")
        validators = {}
        for topic in ("/state", "/decision", "/episode"):
            s = schemas[topic]
            ok = s.encoding == "jsonschema" and by_topic[topic].message_encoding == "json"
            report(ok, f"{path}: {topic} is JSON with a jsonschema schema ({s.name})")
            schema = json.loads(s.data)
            validators[topic] = jsonschema.validators.validator_for(schema)(schema)

        seen = {t: 0 for t in expected}
        invalid = []
        rewards = []
        end = None
        rule = None
        bad_scenes = 0
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            seen[topic] = seen.get(topic, 0) + 1
            if topic == "/scene":
                # Decoded with the FileDescriptorSet this file carries, nothing else.
                decoded = protobuf.decoder_for(channel.message_encoding, schema)(message.data)
                ids = {e.id for e in decoded.entities}
                frames = {e.frame_id for e in decoded.entities}
                uavs = {f"uav/{i}" for i in range(args.agents)}
                if frames != {"world"} or not uavs <= ids or "obstacles" not in ids:
                    bad_scenes += 1
                continue
            doc = json.loads(message.data)
            errors = list(validators[topic].iter_errors(doc))
            if errors:
                invalid.append(f"{topic} #{seen[topic]}: {errors[0].message}")
            if topic == "/state":
                rewards.append((doc["step"], doc["reward"]["total"]))
            elif topic == "/episode" and doc["phase"] == "end":
                end = doc
            elif topic == "/episode" and doc["phase"] == "start":
                rule = doc["config"]["reward"]["episode_return"]
        report(seen == expected, f"{path}: messages read {seen} == {expected}")
        report(bad_scenes == 0, f"{path}: {seen['/scene']} /scene messages decode as SceneUpdates in frame world "
               f"with {args.agents} UAVs ({bad_scenes} bad)")
        report(not invalid, f"{path}: every JSON message validates against its schema {invalid[:3]}")
        rewards.sort()
        total = 0.0
        if rule == "step-sum":
            for _, r in rewards:
                total += r
        else:
            # The windows start at step 0; a last, shorter window counts with its own mean.
            k = args.decision_interval
            values = [r for _, r in rewards]
            for w in range(0, len(values), k):
                window = 0.0
                for r in values[w:w + k]:
                    window += r
                total += window * (1.0 / len(values[w:w + k]))
        report(rule in ("window-mean", "step-sum"), f"{path}: the start message names the return rule ({rule})")
        report(end is not None and end["reward"] == total,
               f"{path}: recorded return {end and end['reward']} == the /state rewards added up by {rule}: {total}")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--agents", type=int, required=True)
    p.add_argument("--scene-every", type=int, required=True)
    p.add_argument("--decision-interval", type=int, required=True)
    p.add_argument("files", nargs="+")
    args = p.parse_args()
    passed, failed = 0, 0

    def report(ok, what):
        nonlocal passed, failed
        if ok:
            passed += 1
        else:
            failed += 1
            print(f"FAILED: {what}")

    for path in args.files:
        try:
            check_file(path, args, report)
        except Exception as e:  # a reader error is a failed check, not a crash of the checker
            report(False, f"{path}: {type(e).__name__}: {str(e)[:300]}")
    print(f"mcap_check: {passed} passed, {failed} failed")
    return 1 if failed or passed == 0 else 0


if __name__ == "__main__":
    sys.exit(main())
