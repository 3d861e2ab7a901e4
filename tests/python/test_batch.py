"""`python -m uwcore.batch` on a local Ray instance: the same per-frame results as one process."""

import json
import os

import ray  # noqa: F401  installed by scripts/setup.sh (python/requirements-server.txt); a missing ray fails, not skips

import uwcore
from uwcore import batch


def frames(summary_dir, rec):
    return json.loads((summary_dir / f"{rec}.json").read_text())["frames"]


def test_ray_batch_equals_the_single_process_run(tmp_path):
    # Property: two recordings split into segments of 2 pairs and run as Ray tasks give, frame
    # for frame, the same pair indices, stamps, point counts, disparity digests and RMSE as the
    # in-process run; every pair is processed once.
    recs = tmp_path / "recordings"
    recs.mkdir()
    for seed in (1, 2):
        uwcore.synth_sequence(
            str(recs / f"r{seed}.mcap"),
            5,
            size=(160, 120),
            supersample=1,
            seed=seed,
            drop_probability=0.0,
        )
    batch.run(sorted(str(p) for p in recs.glob("*.mcap")), tmp_path / "one", segment_pairs=2)
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    code = batch.main([str(recs), "--out", str(tmp_path / "ray"), "--ray", "--segment-pairs", "2"])
    assert code == 0
    for rec in ("r1", "r2"):
        a, b = frames(tmp_path / "one", rec), frames(tmp_path / "ray", rec)
        assert [f["index"] for f in a] == list(range(5))
        keys = [
            "index",
            "left_stamp_ns",
            "right_stamp_ns",
            "points",
            "triangles",
            "disparity_digest",
            "rmse_mm",
        ]
        assert [{k: f[k] for k in keys} for f in a] == [{k: f[k] for k in keys} for f in b]
    s = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert s["segments"] == 6 and all(r["processed"] == 5 for r in s["recordings"].values())
    assert (tmp_path / "ray" / "r1" / "segment_000004.mcap").exists()
