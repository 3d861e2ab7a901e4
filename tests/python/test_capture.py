"""Recordings written by uw (a simulated sequence and `process` results) read by the Python
`mcap` package, their Foxglove protobuf messages decoded with their own schemas."""

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

import uwcore


def decoder(schema):
    """A protobuf class for an MCAP schema (a FileDescriptorSet), as Foxglove decodes them."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def read(path: Path):
    with open(path, "rb") as f:
        return [(s, c, m) for s, c, m in make_reader(f).iter_messages()]


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    d = tmp_path_factory.mktemp("seq")
    seq = d / "seq.mcap"
    s = uwcore.synth_sequence(
        str(seq), 6, size=(160, 120), supersample=1, seed=4, drop_probability=0.0
    )
    assert (s.frames, s.dropped_left, s.dropped_right) == (6, 0, 0)
    assert s.bytes == seq.stat().st_size and s.to_dict()["frames"] == 6
    return seq


def test_sequence_recording_is_readable_with_its_schemas(sequence):
    # Property: every topic of `synth sequence` is there once per frame, with Foxglove schema
    # names; images decode (PNG inside CompressedImage) and the truth disparity is 32FC1 of the
    # image size; the rig is attached.
    msgs = read(sequence)
    counts = Counter(c.topic for _, c, _ in msgs)
    for t in [
        "/left/image",
        "/right/image",
        "/left/mask",
        "/right/mask",
        "/truth/disparity",
        "/truth/mesh",
        "/truth/pose",
        "/truth/frame",
    ]:
        assert counts[t] == 6, (t, counts)
    schema, _, m = next(x for x in msgs if x[1].topic == "/left/image")
    assert schema.name == "foxglove.CompressedImage" and schema.encoding == "protobuf"
    img = decoder(schema).FromString(m.data)
    assert img.format == "png" and img.data[:4] == b"\x89PNG"
    schema, _, m = next(x for x in msgs if x[1].topic == "/truth/disparity")
    d = decoder(schema).FromString(m.data)
    assert (d.width, d.height, d.encoding) == (160, 120, "32FC1")
    disp = np.frombuffer(d.data, dtype="<f4").reshape(120, 160)
    assert np.isfinite(disp).sum() > 500 and np.nanmax(disp) > 5
    with open(sequence, "rb") as f:
        names = [a.name for a in make_reader(f).iter_attachments()]
    assert names == ["rig.json"]


def test_process_results_are_foxglove_messages(sequence, tmp_path):
    # Properties: `process` results hold one message per pair on each topic; the point cloud
    # decodes to finite points near the fish's depth (0.45-0.8 m); /metrics is JSON with the
    # pair index; the summary has the documented keys.
    out = tmp_path / "result.mcap"
    s = json.loads(uwcore.process_recording_json(str(sequence), str(out)))
    for k in ["frames_read", "pairs", "processed", "failed", "pairs_per_second", "rmse_mm"]:
        assert k in s
    assert (s["pairs"], s["processed"], s["failed"]) == (6, 6, 0)
    msgs = read(out)
    counts = Counter(c.topic for _, c, _ in msgs)
    for t in [
        "/rectified/left",
        "/rectified/right",
        "/disparity",
        "/cloud",
        "/mesh",
        "/tf",
        "/metrics",
    ]:
        assert counts[t] == 6, (t, counts)
    schema, _, m = next(x for x in msgs if x[1].topic == "/cloud")
    pc = decoder(schema).FromString(m.data)
    pts = np.frombuffer(pc.data, dtype=np.dtype([("xyz", "<f4", 3), ("rgba", "u1", 4)]))
    z = pts["xyz"][:, 2]
    assert len(pts) > 300 and np.all(np.isfinite(z)) and 0.45 < np.median(z) < 0.8
    metrics = [json.loads(m.data) for _, c, m in msgs if c.topic == "/metrics"]
    assert sorted(x["index"] for x in metrics) == list(range(6))
    # The one metrics record: every /metrics message and every summary frame carries all of
    # `SCORE_FIELDS` (the sequence has truth, so the RMSE is a number).
    for rec in metrics + s["frames"]:
        assert set(uwcore.SCORE_FIELDS) <= set(rec), sorted(set(uwcore.SCORE_FIELDS) - set(rec))
        assert rec["rmse_mm"] is not None and rec["points"] > 100
    schema, _, m = next(x for x in msgs if x[1].topic == "/mesh")
    mesh = decoder(schema).FromString(m.data)
    tri = mesh.entities[0].triangles[0]
    assert (
        len(tri.indices) % 3 == 0 and len(tri.indices) > 100 and max(tri.indices) < len(tri.points)
    )
