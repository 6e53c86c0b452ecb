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


def test_a_clip_is_read_from_its_first_frame_and_every_step_th_counts_from_there():
    from bench.common import SAMPLE, kept_frames

    chosen = Clip(SAMPLE, 7, heldout.GT_HEIGHT, first=5)
    assert [index for index, _, _ in kept_frames(chosen)] == list(range(5, 12))
    assert [index for index, _, _ in kept_frames(chosen, step=2)] == [5, 7, 9, 11]


def test_the_intel_clip_starts_where_people_have_come_in():
    intel = next(c for c in heldout.held_out_clips() if c.name.startswith("intel"))
    assert (intel.first, intel.frames) == (300, 100)


def test_the_section_plots_each_clips_ap_and_links_the_plot(tmp_path):
    rows = [{"clip": clip, "model": model, "step": step, "frames": 10, "ap": 50.0, "mota": 1.0,
             "id_switches": 0}
            for model in ("a.onnx", "b.onnx") for step in (1, 2) for clip in ("x.mp4", "all")]
    lines = heldout.section({"clips": ["x.mp4"], "rows": rows}, tmp_path)
    assert (tmp_path / "held_out_ap.png").stat().st_size > 0
    assert "![AP per held-out clip](held_out_ap.png)" in lines
