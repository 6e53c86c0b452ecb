"""JsonLinesWriter: a header line, then a whole line per frame, kept even when the run fails."""

import json

import pytest

from staf_deploy.atomic import OutputError
from staf_deploy.formats import make_writer
from test_writers import FRAMES, MODEL, SKELETON, VIDEO


def read_lines(path):
    text = path.read_text()
    assert text.endswith("\n")
    return [json.loads(line) for line in text.splitlines()]


def test_header_then_one_line_per_frame(tmp_path):
    out = tmp_path / "t.jsonl"
    with make_writer("jsonl", out, VIDEO, MODEL, SKELETON) as writer:
        writer.write(FRAMES[0])
        assert len(read_lines(out)) == 2  # on disk already, before close()
        for frame in FRAMES[1:]:
            writer.write(frame)
    header, *frames = read_lines(out)
    assert header["video"] == VIDEO and header["model"] == MODEL
    assert header["keypoints"] == list(SKELETON["keypoints"])
    assert [frame["index"] for frame in frames] == [0, 1, 2]
    assert frames[0]["people"][0]["id"] == 1 and frames[1]["people"] == []
    assert all("wall_time" not in frame for frame in frames)
    # The same frame objects as tracks.json's.
    with make_writer("json", tmp_path / "t.json", VIDEO, MODEL, SKELETON) as writer:
        for frame in FRAMES:
            writer.write(frame)
    assert json.loads((tmp_path / "t.json").read_text())["frames"] == frames


def test_lines_written_before_a_failure_are_kept(tmp_path):
    out = tmp_path / "t.jsonl"
    with pytest.raises(RuntimeError):
        with make_writer("jsonl", out, VIDEO, MODEL, SKELETON) as writer:
            writer.write(FRAMES[0])
            raise RuntimeError
    assert [line.get("index") for line in read_lines(out)] == [None, 0]


def test_live_lines_carry_wall_time(tmp_path):
    out = tmp_path / "t.jsonl"
    frame = FRAMES[0]
    frame.wall_time, saved = 1797000000.1234, frame.wall_time
    try:
        with make_writer("jsonl", out, dict(VIDEO, live=True), MODEL, SKELETON) as writer:
            writer.write(frame)
    finally:
        frame.wall_time = saved
    header, line = read_lines(out)
    assert header["video"]["live"] is True and line["wall_time"] == 1797000000.123


def test_unwritable_path(tmp_path):
    with pytest.raises(OutputError, match="cannot write"):
        make_writer("jsonl", tmp_path / "missing" / "t.jsonl", VIDEO, MODEL, SKELETON)
