"""A PNG montage of staf-track's overlay of a clip, one row per model: to look at before
shipping a model (missed people, wrong limbs, ids that jump show at a glance).

    python -m bench.montage VIDEO -o montage.png [--models M.onnx ...] [--options "..." ...]
        [--frames 4] [--max-frames 100] [--width 480]

Each model, with each of --options (staf-track options, e.g. "--height 368"), tracks the clip's
first --max-frames frames as `staf-track --render` does; the montage shows --frames of them,
evenly spaced, with the model's file name and the options over each row.
"""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from staf_deploy.video import open_video

from .common import default_model


def overlay_frames(video, model, max_frames, count, options=""):
    """`count` evenly spaced frames of staf-track's overlay of the video, with `options`."""
    with tempfile.TemporaryDirectory() as folder:
        overlay = Path(folder) / "overlay.mp4"
        subprocess.run([sys.executable, "-m", "staf_cli.track", str(video), "-o",
                        str(Path(folder) / "tracks.json"), "--model", str(model), "--render",
                        str(overlay), "--max-frames", str(max_frames), "--quiet",
                        *options.split()], check=True)
        frames = [frame for _, _, frame in open_video(overlay).frames()]
    wanted = np.linspace(0, len(frames) - 1, count).round().astype(int)
    return [(int(i), frames[i]) for i in wanted]


def montage(rows, width):
    """rows: (title, [(index, frame)]) -> one image, each frame `width` wide and captioned."""
    lines = []
    for title, frames in rows:
        tiles = []
        for index, frame in frames:
            tile = cv2.resize(frame, (width, round(frame.shape[0] * width / frame.shape[1])))
            cv2.rectangle(tile, (0, 0), (width, 22), (0, 0, 0), cv2.FILLED)
            cv2.putText(tile, f"{title}  frame {index}", (4, 16), cv2.FONT_HERSHEY_SIMPLEX,
                        0.45, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(tile)
        lines.append(np.hstack(tiles))
    return np.vstack(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("video", type=Path)
    parser.add_argument("-o", "--output", type=Path, required=True)
    parser.add_argument("--models", nargs="+", type=Path, default=[default_model()])
    parser.add_argument("--options", nargs="+", default=[""],
                        help="staf-track options, one row each (quote each set)")
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--max-frames", type=int, default=100)
    parser.add_argument("--width", type=int, default=480)
    args = parser.parse_args()
    rows = [((model.name if model.parent.name == "models" else
              f"{model.parent.name}/{model.name}") + (f" {options}" if options else ""),
             overlay_frames(args.video, model, args.max_frames, args.frames, options))
            for model in args.models for options in args.options]
    cv2.imwrite(str(args.output), montage(rows, args.width))


if __name__ == "__main__":
    main()
