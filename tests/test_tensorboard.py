"""TensorBoard scalars from the training log, when tensorboardX is installed (read back from the event file)."""

from __future__ import annotations

import json
import struct

import pytest

tensorboardX = pytest.importorskip("tensorboardX")

from tensorboardX.proto import event_pb2  # noqa: E402

from uavjax.train import MetricsLog  # noqa: E402


def read_scalars(folder) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value)]} of every event file in folder (TFRecord framing: length, crc, data, crc)."""
    scalars: dict[str, list[tuple[int, float]]] = {}
    for path in sorted(folder.glob("events.out.tfevents.*")):
        data, offset = path.read_bytes(), 0
        while offset < len(data):
            (length,) = struct.unpack("<Q", data[offset:offset + 8])
            event = event_pb2.Event.FromString(data[offset + 12:offset + 12 + length])
            offset += 12 + length + 4
            for value in event.summary.value:
                scalars.setdefault(value.tag, []).append((event.step, value.simple_value))
    return scalars


def test_metrics_log_writes_jsonl_and_tensorboard_scalars(tmp_path):
    log = MetricsLog(tmp_path)
    records = [{"epoch": 1, "stage": "stage1-fixed", "env_steps": 100, "image_error": 0.5, "td3/critic_loss": 2.0},
               {"epoch": 2, "stage": "stage1-fixed", "env_steps": 200, "image_error": 0.25, "td3/critic_loss": 1.0}]
    for record in records:
        log.write(record)
    log.close()
    assert [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()] == records
    scalars = read_scalars(tmp_path / "tensorboard")
    assert scalars["image_error"] == [(100, 0.5), (200, 0.25)]
    assert scalars["td3/critic_loss"] == [(100, 2.0), (200, 1.0)]
    assert scalars["epoch"] == [(100, 1.0), (200, 2.0)] and "stage" not in scalars  # numbers only, x = env steps
