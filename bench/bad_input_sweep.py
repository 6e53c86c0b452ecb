"""The bad-input sweep: about 70 hostile or careless uses of staf-track and staf-export, as a new
user would try them, each in a fresh folder; prints a Markdown table of what happened.

    python bench/bad_input_sweep.py [--only WORD] [--cases 1-35] > sweep.md

Columns: the case, the command (run by bash in the case's folder, which holds v.mp4, a copy of
the sample, and whatever the case prepared), the exit status, the first error line (or the last
line when there is none) with the number of warning lines, and what the run changed in the
folder: new files, and inputs changed or removed (a destroyed input shows there).

The full-disk and read-only cases mount small tmpfs file systems and the device-node case runs
mknod, so they need root; elsewhere they are reported as skipped.
"""

import argparse
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")  # the setup's own writers warn about tiny sizes
import cv2  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "vtest-walkers.mp4"
DEFAULT_MODEL = REPO / "models" / "staf-II-B-coco18.onnx"
WEIGHTS = REPO.parent / "shared" / "data" / "tfpose_mobilenet_thin_graph_opt.pb"
BIN = Path(sys.executable).parent
ROOT = os.name == "posix" and os.geteuid() == 0

FAST = "--max-frames 2 --quiet"


def write_video(path, size, frames=2, fourcc="MJPG", value=None):
    width, height = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10, (width, height))
    capture = cv2.VideoCapture(str(SAMPLE))
    for _ in range(frames):
        ok, frame = capture.read()
        writer.write(np.full((height, width, 3), value, np.uint8) if value is not None
                     else cv2.resize(frame, (width, height)))
    writer.release()
    capture.release()


def corrupt_mid_stream(path):
    write_video(path, (384, 288), frames=6)
    data = bytearray(path.read_bytes())
    starts = [i for i in range(len(data) - 2) if data[i:i + 3] == b"\xff\xd8\xff"]
    data[starts[3]:starts[4]] = bytes(starts[4] - starts[3])
    path.write_bytes(bytes(data))


def model_with_card(path, card_text):
    import onnx

    model = onnx.load(str(DEFAULT_MODEL))
    for prop in model.metadata_props:
        if prop.key == "staf_card":
            prop.value = card_text
    onnx.save(model, str(path))


def shipped_card():
    import onnx

    model = onnx.load(str(DEFAULT_MODEL), load_external_data=False)
    return json.loads(next(p.value for p in model.metadata_props if p.key == "staf_card"))


def edited_card(edit):
    card = shipped_card()
    edit(card)
    return json.dumps(card)


def card_that_lies():
    """A card promising 76 TAF channels of a Model II-A graph (36): passes the card check."""
    card = shipped_card()
    from staf_deploy.skeletons import SKELETONS, taf_links
    links = taf_links(SKELETONS["COCO-18"], "A")
    card["taf_links"] = links
    card["outputs"]["tafs"][1] = 2 * len(links)
    return json.dumps(card)


def plain_onnx(path):
    import onnx
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("Identity", ["image"], ["heatmaps"])], "plain",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3])],
        [helper.make_tensor_value_info("heatmaps", TensorProto.FLOAT, [1, 3])])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)]), str(path))


def mount_tmpfs(folder, options):
    folder.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], check=True)


def fill(folder):
    fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        while os.write(fd, b"\0" * 4096):
            pass
    except OSError:
        pass
    finally:
        os.close(fd)


def full_disk(d):
    mount_tmpfs(d / "full", "size=64k")
    fill(d / "full")


def needs_root(setup):
    def wrapped(d):
        if not ROOT:
            raise Skip("needs root")
        setup(d)
    return wrapped


class Skip(Exception):
    pass


# (case, setup(folder) or None, command, options)
CASES = [
    # Videos
    ("missing video", None, f"staf-track nope.mp4 -o t.json {FAST}", {}),
    ("text file named .mp4", lambda d: (d / "notes.mp4").write_text("not a video"),
     f"staf-track notes.mp4 -o t.json {FAST}", {}),
    ("empty file", lambda d: (d / "empty.mp4").write_bytes(b""), f"staf-track empty.mp4 -o t.json {FAST}", {}),
    ("random bytes .avi", lambda d: (d / "r.avi").write_bytes(os.urandom(100_000)),
     f"staf-track r.avi -o t.json {FAST}", {}),
    ("truncated mp4, first 100 KB", lambda d: (d / "cut.mp4").write_bytes(SAMPLE.read_bytes()[:100_000]),
     f"staf-track cut.mp4 -o t.json {FAST}", {}),
    ("truncated mp4, half", lambda d: (d / "half.mp4").write_bytes(
        SAMPLE.read_bytes()[:SAMPLE.stat().st_size // 2]), "staf-track half.mp4 -o t.json --quiet", {}),
    ("zero-frame avi", lambda d: cv2.VideoWriter(str(d / "z.avi"), cv2.VideoWriter_fourcc(*"MJPG"),
                                                 10, (64, 48)).release(),
     f"staf-track z.avi -o t.json {FAST}", {}),
    ("a folder as the video", lambda d: (d / "folder").mkdir(), f"staf-track folder -o t.json {FAST}", {}),
    ("corrupt frame mid-stream", lambda d: corrupt_mid_stream(d / "bad.avi"),
     "staf-track bad.avi -o t.json --height 184 --quiet", {}),
    ("image pattern, no images", lambda d: (d / "imgs").mkdir(),
     f"staf-track 'imgs/%06d.jpg' -o t.json {FAST}", {}),
    ("a still image as the video", lambda d: cv2.imwrite(str(d / "still.jpg"),
                                                         cv2.VideoCapture(str(SAMPLE)).read()[1]),
     f"staf-track still.jpg -o t.json {FAST}", {}),
    ("video named x_100%.mp4 (posetrack18 name)", lambda d: shutil.copy(SAMPLE, d / "x_100%.mp4"),
     "staf-track 'x_100%.mp4' -o p.json --format posetrack18 --max-frames 1 --quiet && "
     "python -c \"import json; print(json.load(open('p.json'))['images'][0]['file_name'])\"", {}),
    # Odd sizes
    ("1x1 video", lambda d: write_video(d / "one.avi", (1, 1)), f"staf-track one.avi -o t.json {FAST}", {}),
    ("7x5 video", lambda d: write_video(d / "tiny.avi", (7, 5)), f"staf-track tiny.avi -o t.json {FAST}", {}),
    ("333x257 video", lambda d: write_video(d / "odd.avi", (333, 257)),
     f"staf-track odd.avi -o t.json {FAST}", {}),
    ("2000x40 strip", lambda d: write_video(d / "strip.avi", (2000, 40), value=128),
     f"staf-track strip.avi -o t.json {FAST}", {}),
    ("40x2000 strip", lambda d: write_video(d / "tall.avi", (40, 2000), value=128),
     f"staf-track tall.avi -o t.json {FAST}", {}),
    ("3840x2160 video", lambda d: write_video(d / "uhd.avi", (3840, 2160), frames=1),
     f"staf-track uhd.avi -o t.json {FAST}", {}),
    # Options
    ("--height 0", None, f"staf-track v.mp4 -o t.json --height 0 {FAST}", {}),
    ("--height 10000", None, f"staf-track v.mp4 -o t.json --height 10000 {FAST}", {}),
    ("--height abc", None, f"staf-track v.mp4 -o t.json --height abc {FAST}", {}),
    ("--max-frames 0", None, "staf-track v.mp4 -o t.json --max-frames 0 --quiet", {}),
    ("--start past the end", None, f"staf-track v.mp4 -o t.json --start 1000 {FAST}", {}),
    ("--start -1", None, f"staf-track v.mp4 -o t.json --start -1 {FAST}", {}),
    ("--format csv", None, f"staf-track v.mp4 -o t.csv --format csv {FAST}", {}),
    ("--provider tpu", None, f"staf-track v.mp4 -o t.json --provider tpu {FAST}", {}),
    ("--precision int8", None, f"staf-track v.mp4 -o t.json --precision int8 {FAST}", {}),
    ("--occlusion-memory -1", None, f"staf-track v.mp4 -o t.json --occlusion-memory -1 {FAST}", {}),
    ("no -o", None, f"staf-track v.mp4 {FAST}", {}),
    ("--multi-scale --height 2048", None,
     f"staf-track v.mp4 -o t.json --multi-scale --height 2048 {FAST}", {}),
    ("--multi-scale --height 1024 (at the cap)", None,
     "staf-track v.mp4 -o t.json --multi-scale --height 1024 --max-frames 1 --quiet", {}),
    # Models
    ("missing model", None, f"staf-track v.mp4 -o t.json --model nope.onnx {FAST}", {}),
    ("a folder as the model", lambda d: (d / "m").mkdir(), f"staf-track v.mp4 -o t.json --model m {FAST}", {}),
    ("garbage model", lambda d: (d / "g.onnx").write_bytes(b"\0" * 100),
     f"staf-track v.mp4 -o t.json --model g.onnx {FAST}", {}),
    ("ONNX without a card", lambda d: plain_onnx(d / "plain.onnx"),
     f"staf-track v.mp4 -o t.json --model plain.onnx {FAST}", {}),
    ("card not JSON", lambda d: model_with_card(d / "c.onnx", "{'stride': 8"),
     f"staf-track v.mp4 -o t.json --model c.onnx {FAST}", {}),
    ("card a JSON list", lambda d: model_with_card(d / "c.onnx", "[1, 2]"),
     f"staf-track v.mp4 -o t.json --model c.onnx {FAST}", {}),
    ("card nested 100,000 deep", lambda d: model_with_card(d / "c.onnx", "[" * 100_000 + "]" * 100_000),
     f"staf-track v.mp4 -o t.json --model c.onnx {FAST}", {}),
    ("card without stride", lambda d: model_with_card(d / "c.onnx", edited_card(lambda c: c.pop("stride"))),
     f"staf-track v.mp4 -o t.json --model c.onnx {FAST}", {}),
    ("card without state", lambda d: model_with_card(d / "c.onnx", edited_card(lambda c: c.pop("state"))),
     f"staf-track v.mp4 -o t.json --model c.onnx {FAST}", {}),
    ('card "state": []', lambda d: model_with_card(d / "c.onnx", edited_card(lambda c: c.update(state=[]))),
     f"staf-track v.mp4 -o t.json --model c.onnx {FAST}", {}),
    ("outputs that break the card", lambda d: model_with_card(d / "c.onnx", card_that_lies()),
     f"staf-track v.mp4 -o t.json --model c.onnx {FAST}", {}),
    ("out of memory (ulimit -v 2.5 GB, height 2048)", None,
     "ulimit -v 2500000; staf-track v.mp4 -o t.json --height 2048 --max-frames 1 --quiet", {}),
    # Outputs
    ("-o in a missing folder", None, f"staf-track v.mp4 -o missing/t.json {FAST}", {}),
    ("-o in /proc", None, f"staf-track v.mp4 -o /proc/t.json {FAST}", {}),
    ("-o on a read-only file system", needs_root(lambda d: mount_tmpfs(d / "ro", "ro,size=64k")),
     f"staf-track v.mp4 -o ro/t.json {FAST}", {}),
    ("-o an existing folder (json)", lambda d: (d / "out").mkdir(), f"staf-track v.mp4 -o out {FAST}", {}),
    ("-o a non-empty folder (openpose)", lambda d: ((d / "out").mkdir(), (d / "out" / "a").write_text("x")),
     f"staf-track v.mp4 -o out --format openpose {FAST}", {}),
    ("-o x/ (json)", None, f"staf-track v.mp4 -o x/ {FAST}", {}),
    ("-o the input video", None, f"staf-track v.mp4 -o v.mp4 {FAST}", {}),
    ("--render the input video", None, f"staf-track v.mp4 -o t.json --render v.mp4 {FAST}", {}),
    ("-o a hard link to the video", lambda d: os.link(d / "v.mp4", d / "same.mp4"),
     f"staf-track v.mp4 -o same.mp4 {FAST}", {}),
    ("-o the model", lambda d: shutil.copy(DEFAULT_MODEL, d / "m.onnx"),
     f"staf-track v.mp4 --model m.onnx -o m.onnx {FAST}", {}),
    ("-o X --render X", None, f"staf-track v.mp4 -o X --render X {FAST}", {}),
    ("-o a FIFO", lambda d: os.mkfifo(d / "fifo"), f"staf-track v.mp4 -o fifo {FAST}", {}),
    ("-o a character device", needs_root(lambda d: os.mknod(d / "null", 0o20666, os.makedev(1, 3))),
     f"staf-track v.mp4 -o null {FAST} && ls -l null", {}),
    ("-o a symbolic link", lambda d: ((d / "real.json").write_text("old"),
                                      (d / "link.json").symlink_to("real.json")),
     f"staf-track v.mp4 -o link.json {FAST} && ls -l link.json | cut -c1", {}),
    ("replaced file keeps mode 600", lambda d: ((d / "t.json").write_text("old"),
                                                os.chmod(d / "t.json", 0o600)),
     f"staf-track v.mp4 -o t.json {FAST} && stat -c %a t.json", {}),
    ("--render r.txt (bad name)", None, f"staf-track v.mp4 -o t.json --render r.txt {FAST}", {}),
    ("full disk, json", needs_root(full_disk), f"staf-track v.mp4 -o full/t.json {FAST}", {}),
    ("full disk, openpose", needs_root(full_disk),
     f"staf-track v.mp4 -o full/frames --format openpose {FAST}", {}),
    ("full disk, render", needs_root(lambda d: mount_tmpfs(d / "small", "size=64k")),
     f"staf-track v.mp4 -o t.json --render small/r.mp4 {FAST}", {}),
    ("staf-export -o in a missing folder", None,
     f"staf-export --weights {WEIGHTS} -o missing/m.onnx", {}),
    ("staf-export -o its --weights", lambda d: shutil.copy(WEIGHTS, d / "w.pb"),
     "staf-export --weights w.pb -o w.pb", {}),
    ("staf-export missing weights", None, "staf-export --weights nope.pb -o m.onnx", {}),
    # Signals (sent once both temporary outputs exist and the first frame is done)
    ("SIGINT, earlier output kept", lambda d: (d / "t.json").write_text("earlier"),
     "staf-track v.mp4 -o t.json --render r.mp4 --quiet", {"signal": signal.SIGINT}),
    ("SIGTERM, openpose", None, "staf-track v.mp4 -o frames --format openpose --render r.mp4 --quiet",
     {"signal": signal.SIGTERM}),
    ("SIGHUP, posetrack18", None, "staf-track v.mp4 -o p.json --format posetrack18 --render r.mp4 --quiet",
     {"signal": signal.SIGHUP}),
    ("SIGHUP under nohup", None, "nohup staf-track v.mp4 -o t.json --max-frames 20 --quiet 2>&1",
     {"signal": signal.SIGHUP}),
    # Sound runs, and run-to-run identity
    ("the sample, json + render", None, "staf-track v.mp4 -o t.json --render r.mp4 --max-frames 10 --quiet", {}),
    ("byte-identical json", None,
     "staf-track v.mp4 -o a.json --max-frames 10 --quiet && staf-track v.mp4 -o b.json "
     "--max-frames 10 --quiet && cmp a.json b.json && echo identical", {}),
    ("byte-identical openpose", None,
     "staf-track v.mp4 -o a --format openpose --max-frames 5 --quiet && staf-track v.mp4 -o b "
     "--format openpose --max-frames 5 --quiet && diff -r a b && echo identical", {}),
    ("byte-identical render", None,
     "staf-track v.mp4 -o a.json --render a.mp4 --max-frames 5 --quiet && staf-track v.mp4 -o "
     "b.json --render b.mp4 --max-frames 5 --quiet && cmp a.mp4 b.mp4 && echo identical", {}),
]


def snapshot(folder):
    state = {}
    for path in sorted(folder.rglob("*")):
        name = str(path.relative_to(folder))
        if name.split("/")[0] in ("full", "small", "ro") and name.count("/") == 0:
            continue  # the mount points themselves
        if path.is_symlink():
            state[name] = "link:" + os.readlink(path)
        elif path.is_file():
            state[name] = hashlib.sha256(path.read_bytes()).hexdigest()
        elif path.is_dir():
            state[name] = "dir"
        else:
            state[name] = f"special:{os.stat(path).st_mode:o}"
    return state


def changes(before, after):
    new = [n for n in after if n not in before and not n.startswith(("full/filler",))]
    gone = [n for n in before if n not in after]
    changed = [n for n in before if n in after and before[n] != after[n]]
    # A folder's files are summed up, not listed.
    folders = {n for n in new if after[n] == "dir"}
    shown = [n for n in new if not any(n.startswith(f + "/") for f in folders)]
    shown = [f"{n}/ ({sum(1 for m in new if m.startswith(n + '/'))} files)" if n in folders
             else n for n in shown]
    return ", ".join(shown + [f"CHANGED {n}" for n in changed] + [f"REMOVED {n}" for n in gone]) \
        or "nothing"


def run_case(folder, command, options):
    environment = dict(os.environ, PATH=f"{BIN}:{os.environ['PATH']}")
    if "signal" not in options:
        completed = subprocess.run(["bash", "-c", command], cwd=folder, env=environment,
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                   timeout=600)
        return completed.returncode, completed.stdout
    process = subprocess.Popen(["bash", "-c", "exec " + command], cwd=folder, env=environment,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 120
    while process.poll() is None and time.monotonic() < deadline:
        partial = [p for p in folder.iterdir() if ".partial" in p.name]
        if partial and (len(partial) == 2 or "--render" not in command):
            time.sleep(1.0)
            break
        time.sleep(0.05)
    process.send_signal(options["signal"])
    output, _ = process.communicate(timeout=120)
    return process.returncode, output


def message(output):
    """The first error line, else the last line; and how many warning and other lines came."""
    lines = [line for line in output.strip().splitlines() if line.strip()]
    warnings = sum(line.startswith("warning:") for line in lines)
    errors = [line for line in lines if line.startswith("Error")]
    text = errors[0] if errors else lines[-1] if lines else ""
    if "Traceback" in output:
        text = "TRACEBACK: " + lines[-1]
    notes = [f"{warnings} warning line{'s' * (warnings != 1)}"] if warnings else []
    if len(lines) > 1 + warnings:
        notes.append(f"{len(lines)} lines in all")
    return text.replace("|", "\\|")[:160] + (f" ({'; '.join(notes)})" if notes else "")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=None, help="Run only cases whose name contains this.")
    parser.add_argument("--cases", default=None, help="Run only these numbers, e.g. 1-35.")
    arguments = parser.parse_args()
    first, last = map(int, arguments.cases.split("-")) if arguments.cases else (1, len(CASES))
    print("| # | case | command | exit | message | files left |")
    print("|---|---|---|---|---|---|")
    scratch = Path(tempfile.mkdtemp(prefix="staf-sweep-"))
    try:
        for number, (name, setup, command, options) in enumerate(CASES, 1):
            if arguments.only and arguments.only not in name or not first <= number <= last:
                continue
            folder = scratch / f"case{number:02d}"
            folder.mkdir()
            shutil.copy(SAMPLE, folder / "v.mp4")
            try:
                if setup is not None:
                    setup(folder)
            except Skip as skip:
                print(f"| {number} | {name} | `{command}` | - | skipped: {skip} | - |", flush=True)
                continue
            before = snapshot(folder)
            code, output = run_case(folder, command, options)
            left = changes(before, snapshot(folder))
            shown_command = command.replace("|", "\\|").replace(str(WEIGHTS), "$WEIGHTS")
            print(f"| {number} | {name} | `{shown_command}` | {code} | {message(output)} | "
                  f"{left} |", flush=True)
            for mount in ("full", "small", "ro"):
                if (folder / mount).is_dir() and os.path.ismount(folder / mount):
                    subprocess.run(["umount", str(folder / mount)], check=True)
    finally:
        for mount in scratch.glob("case*/*"):
            if os.path.ismount(mount):
                subprocess.run(["umount", str(mount)])
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
