"""bench heldout: the row over all clips weighs each clip's AP and MOTA by its frames."""

from pathlib import Path

import bench.heldout as heldout
from bench.common import Clip


def test_the_row_over_all_clips_weighs_each_clip_by_its_frames(monkeypatch):
    figures = {"a.mp4": (30, 60.0, 10.0, 2), "b.mp4": (10, 20.0, -30.0, 5)}

    def fake_track_and_score(options, chosen, step):
        frames, ap, mota, switches = figures[chosen.name]
        return [None] * (frames // step), {"ap": ap, "mota": mota, "id_switches": switches}

    monkeypatch.setattr(heldout, "track_and_score", fake_track_and_score)
    clips = [Clip(Path(name), 100, heldout.GT_HEIGHT) for name in figures]
    *per_clip, everything = heldout.model_rows("m.onnx", clips, 1)
    assert [row["clip"] for row in per_clip] == ["a.mp4", "b.mp4"]
    assert everything == {"clip": "all", "model": "m.onnx", "step": 1, "frames": 40,
                          "ap": 50.0, "mota": 0.0, "id_switches": 7}


def test_a_clip_without_a_figure_is_left_out_of_the_mean():
    rows = [{"frames": 30, "ap": 60.0}, {"frames": 10, "ap": float("nan")}]
    assert heldout.mean_by_frames(rows, "ap") == 60.0


def test_the_clips_are_the_ten_more_scenes_and_cam02():
    names = [clip.name for clip in heldout.held_out_clips()]
    assert len(names) == 11 and names[-1] == "cam02.mp4" and len(set(names)) == 11
