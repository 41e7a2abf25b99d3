"""tools.mcap_log: run logs (JSON lines) as MCAP with Foxglove schemas, readable back."""

from __future__ import annotations

import json
import math
from pathlib import Path

from mcap.reader import make_reader

from tools import mcap_log

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def write_log(folder: Path, robot: int, rows: int) -> None:
    lines = []
    for k in range(rows):
        t = 100.0 + 0.02 * k
        row = {"t": t, "state": "running", "true": [0.1 * k, 0.0, 0.5], "estimate": [0.1 * k, 0.01, 0.5]}
        row["reference"] = [math.nan] * 3 if k == 0 else [0.1 * k, 0.0, 0.5]  # no reference before the first solve
        row.update({"errors": [0.0, 0.01, 0.0], "cycle_ms": 4.0, "solve_ms": 0.5, "dt": 0.02})
        lines.append(json.dumps(row))
    (folder / f"robot{robot}.jsonl").write_text("\n".join(lines) + "\n")


def test_a_robot_log_folder_becomes_one_mcap_file(tmp_path, capsys):
    write_log(tmp_path, 0, 50)
    write_log(tmp_path, 1, 40)
    (tmp_path / "robot1.20261216T063400Z.jsonl").write_text("not json\n")  # an earlier run: left out
    out = tmp_path / "run.mcap"
    assert mcap_log.main([str(tmp_path), "--fleet", str(EXAMPLES / "fleet.toml")]) == 0
    assert "messages from robots 0, 1 (run newest)" in capsys.readouterr().out
    with open(out, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        counts = summary.statistics.channel_message_counts
        topics = {c.topic: (summary.schemas[c.schema_id].name, counts[c.id]) for c in summary.channels.values()}
        first_pose = next(json.loads(m.data) for _, c, m in reader.iter_messages(topics=["/robot0/true"]))
    assert topics["/path"] == ("foxglove.PosesInFrame", 1)
    assert topics["/robot0/true"] == ("foxglove.PoseInFrame", 50)
    assert topics["/robot0/reference"][1] == 49  # NaN poses are left out, not written as null
    assert topics["/robot1/telemetry"] == ("omniformation.Telemetry", 40)
    assert first_pose["frame_id"] == "field"
    assert math.isclose(first_pose["pose"]["orientation"]["z"], math.sin(0.25))


def test_an_empty_folder_is_one_line(tmp_path, capsys):
    assert mcap_log.main([str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == f"python -m tools.mcap_log: {tmp_path}: no robotN.jsonl run logs"
