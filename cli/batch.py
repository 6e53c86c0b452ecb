"""staf-batch: track many videos, one Ray task per video, on a local Ray or a cluster."""

import logging
import os
import sys
from pathlib import Path

import click

from staf_cli import track as staf_track


def _track_choices(name):
    # staf-track's own choices, so the two commands cannot drift apart.
    return next(param.type.choices for param in staf_track.main.params if param.name == name)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("inputs", nargs=-1, required=True)
@click.option("-o", "--output-dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Folder for the outputs (one per video, named after it) and summary.json.")
@click.option("--format", "output_format", type=click.Choice(_track_choices("output_format")),
              default="json", show_default=True, help="As staf-track's --format.")
@click.option("--model", type=click.Path(dir_okay=False), default=None,
              help="STAF step graph (.onnx). Default: the shipped Model I-B.")
@click.option("--provider", type=click.Choice(_track_choices("provider")), default="auto",
              show_default=True, help="onnxruntime execution provider, as staf-track's.")
@click.option("--precision", type=click.Choice(_track_choices("precision")), default="auto",
              show_default=True, help="Network arithmetic, as staf-track's.")
@click.option("--height", type=staf_track.HeightType(), default="auto", show_default=True,
              help=staf_track.HEIGHT_HELP)
@click.option("--budget", type=click.FloatRange(0, min_open=True), default=2.0,
              show_default=True, help=staf_track.BUDGET_HELP)
@click.option("--multi-scale", is_flag=True, help="As staf-track's --multi-scale.")
@click.option("--stride", type=staf_track.StrideType(), default=1, show_default=True,
              help=staf_track.STRIDE_HELP + " auto is chosen for each video.")
@click.option("--fps", type=click.FloatRange(0, min_open=True), default=None,
              help=staf_track.FPS_HELP)
@click.option("--workers", type=click.IntRange(1), default=None,
              help="Videos tracked at once (default: the CPUs Ray has / --cpus-per-task).")
@click.option("--cpus-per-task", type=click.IntRange(1), default=1, show_default=True,
              help="CPUs Ray reserves for each video; also its onnxruntime thread count.")
@click.option("--gpus-per-task", type=click.FloatRange(0), default=0.0, show_default=True,
              help="GPUs Ray reserves for each video (with --provider cuda).")
@click.option("--address", default=None,
              help="A Ray cluster to run on (e.g. ray://head:10001 or auto); default: a local Ray.")
@click.option("--retry-failed", is_flag=True,
              help="Try again the videos that failed in an earlier run (by default a re-run "
              "only does the videos not tried yet).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def main(inputs, output_dir, output_format, model, provider, precision, height, budget,
         multi_scale, stride, fps, workers, cpus_per_task, gpus_per_task, address, retry_failed, quiet):
    """Track every video in INPUTS (files, folders, globs, or .txt lists of paths or URLs).

    A video may be a folder of frames, as in staf-track: a folder holding images (found in
    a folder searched, or named), a quoted glob of images or a %d pattern is one video.

    Each video becomes OUTPUT_DIR/<name>.json (or .jsonl, or a folder for openpose), written
    whole or not at all, so a re-run skips the videos already done (and, without
    --retry-failed, those that failed). A video that fails is reported with its reason and does
    not stop the others. OUTPUT_DIR/summary.json lists every input's status, frames, fps and
    error; its fps leaves out loading the model and compiling (load_seconds,
    compile_seconds). Exit status: 0 when no video failed, 1 otherwise.

    A PoseTrack split (images/val/ with a folder of frames per sequence) with --format
    posetrack18 gives OUTPUT_DIR/SEQUENCE.json per sequence, as PoseTrack names its annotation
    files: staf-eval --gt annotations/val/ --pred OUTPUT_DIR/ scores them (summary.json is left
    out). A sequence folder without images fails with one line.
    """
    from staf_deploy.atomic import OutputError
    from staf_deploy.batch import (
        BatchInputError, collect_inputs, output_names, read_summary, write_summary)
    from staf_deploy.pipeline import TrackOptions

    try:
        videos = collect_inputs(inputs)
    except BatchInputError as error:
        raise click.ClickException(str(error)) from None
    try:
        output_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise click.ClickException(f"cannot create {output_dir}: {error.strerror}") from None
    names = output_names(videos, output_format)
    outputs = {video: os.path.abspath(output_dir / names[video]) for video in videos}
    earlier_records = read_summary(output_dir / "summary.json")
    records = {}
    for video in videos:
        before = earlier_records.get(video, {})
        if os.path.exists(outputs[video]):
            records[video] = {"input": video, "output": outputs[video], "status": "skipped",
                              "frames": before.get("frames"), "seconds": None, "fps": None,
                              "load_seconds": None, "compile_seconds": None, "error": None}
        elif before.get("status") == "failed" and not retry_failed:
            records[video] = {**before, "output": outputs[video]}
    failed_before = sum(record["status"] == "failed" for record in records.values())
    todo = [video for video in videos if video not in records]
    # onnxruntime's intra-op threads: the CPUs Ray gives each task.
    options = TrackOptions(model=model, provider=provider, precision=precision, height=height,
                           budget=budget, multi_scale=multi_scale, threads=cpus_per_task,
                           stride=stride)
    if todo:
        records.update(_run_on_ray(todo, outputs, output_format, options, fps, workers,
                                   cpus_per_task, gpus_per_task, address, quiet))
    ordered = [records[video] for video in videos]
    try:
        totals = write_summary(output_dir / "summary.json", ordered)
    except OutputError as error:
        raise click.ClickException(str(error)) from None
    for record in ordered:
        if record["status"] == "failed":
            reason = record["error"]
            if not reason.startswith(record["input"]):
                reason = f"{record['input']}: {reason}"
            click.echo(f"failed: {reason}", err=True)
    earlier = f" ({failed_before} in an earlier run: --retry-failed tries again)" \
        if failed_before else ""
    click.echo(f"{totals['done']} done, {totals['skipped']} skipped (already done), "
               f"{totals['failed']} failed{earlier}, {totals['frames']} frames; "
               f"summary in {output_dir / 'summary.json'}", err=True)
    sys.exit(1 if totals["failed"] else 0)


def _run_on_ray(videos, outputs, output_format, options, fps, workers, cpus_per_task,
                gpus_per_task, address, quiet):
    try:
        import ray
    except ImportError:
        raise click.ClickException("staf-batch needs Ray: pip install 'staf[batch]'") from None
    from tqdm import tqdm

    from staf_deploy.batch import track_one

    local_cpus = (workers or os.cpu_count() or 1) * cpus_per_task if address is None else None
    try:
        ray.init(address=address, num_cpus=local_cpus, include_dashboard=False,
                 logging_level=logging.ERROR, log_to_driver=False, configure_logging=True)
    except Exception as error:  # noqa: BLE001 -- Ray raises many types for a bad address
        raise click.ClickException(f"cannot start Ray{f' at {address}' if address else ''}: "
                                   f"{str(error).splitlines()[0]}") from None
    try:
        if workers is None:
            workers = max(1, int(ray.cluster_resources().get("CPU", 1) // cpus_per_task))
        task = ray.remote(num_cpus=cpus_per_task, num_gpus=gpus_per_task, max_retries=0)(track_one)
        records, pending, queue = {}, {}, list(videos)
        frames = 0
        bar = tqdm(total=len(videos), unit="video", disable=quiet or not sys.stderr.isatty(),
                   dynamic_ncols=True)
        while queue or pending:
            while queue and len(pending) < workers:  # a bounded number in flight
                video = queue.pop(0)
                pending[task.remote(video, outputs[video], output_format, options, fps)] = video
            (finished,), _ = ray.wait(list(pending), num_returns=1)
            video = pending.pop(finished)
            try:
                record = ray.get(finished)
            except Exception as error:  # noqa: BLE001 -- a worker that died, not a Python error
                record = {"input": video, "output": outputs[video], "status": "failed",
                          "frames": 0, "seconds": None, "fps": None, "load_seconds": None,
                          "compile_seconds": None,
                          "error": f"{type(error).__name__}: {str(error).splitlines()[0]}"}
            records[video] = record
            frames += record["frames"] or 0
            bar.update(1)
            bar.set_postfix(frames=frames, failed=sum(r["status"] == "failed" for r in records.values()),
                            refresh=False)
        bar.close()
        return records
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
