"""staf-eval: PoseTrack AP and MOTA, or COCO keypoint AP, of predictions against ground truth."""

import click

from staf_deploy.atomic import OutputError, write_atomically
from staf_deploy.evaluation import EvaluationError, Rules, evaluate, format_report, report_as_json


class EvaluationFailed(click.ClickException):
    exit_code = 2


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--gt", "gt_path", default=None,
              help="Ground truth: a PoseTrack 2017/2018 JSON file, or a folder with one per sequence.")
@click.option("--coco", "coco_path", default=None,
              help="Instead of --gt: COCO-style keypoint ground truth (any skeleton; keypoints "
                   "are mapped to COCO-17 by name, only the limbs scored where it differs). "
                   "--pred is then COCO keypoint results (staf-track --format coco), and the "
                   "ten COCO OKS figures are printed.")
@click.option("--pred", "pred_path", required=True,
              help="Predictions in either format: a file, or a folder with the same file names.")
@click.option("--json", "json_path", default=None, help="Also write every figure to this JSON file.")
@click.option("--no-tracking", is_flag=True, help="Only the pose estimation AP; no MOTA.")
@click.option("--corrected", is_flag=True,
              help="Fix poseval's bugs instead of reproducing them: keep the last frame of each "
                   "sequence, MOTP from the matches only, empty frames counted as misses or false "
                   "positives, best pairs matched first, tied scores as one threshold, joints "
                   "absent from the ground truth left out, is_labeled respected. Not comparable "
                   "with published numbers.")
def main(gt_path, coco_path, pred_path, json_path, no_tracking, corrected):
    """Evaluate pose estimation (AP, PCKh@0.5) and tracking (MOTA) the PoseTrack way.

    By default the numbers are those of the official evaluator, poseval, with its quirks: the
    last frame of each sequence left out of tracking, MOTP summed over every motmetrics event,
    an empty prediction frame as one dummy miss and false positive per joint, empty
    ground-truth frames dropped, each prediction trying only its best ground-truth person,
    tied scores ranked one by one, and joints absent from the ground truth scoring AP 0 in
    Total. Where poseval would reject the input, or pair its frames otherwise, a warning on
    standard error says so. --corrected fixes all of these.

    Folders (a split): the prediction files are those named as the ground truth's (staf-batch
    --format posetrack18 writes them so); others, such as staf-batch's summary.json, are left
    out with a note, as poseval leaves them. A ground-truth sequence without a prediction file
    is an error, as in poseval. With more than one sequence, a row per sequence follows.

    With --coco GT.json, the standard COCO keypoint figures (OKS AP, AP50, AP75, AR, ...)
    through pycocotools (pip install "staf[eval]").
    """
    if (gt_path is None) == (coco_path is None):
        raise click.UsageError("give one of --gt (PoseTrack) and --coco (COCO keypoints)")
    if coco_path is not None:
        if no_tracking or corrected:
            raise click.UsageError("--no-tracking and --corrected are PoseTrack options; "
                                   "--coco takes neither")
        return _coco(coco_path, pred_path, json_path)
    try:
        report = evaluate(gt_path, pred_path, tracking=not no_tracking,
                          rules=Rules.CORRECTED if corrected else Rules.POSEVAL,
                          progress=_progress_bar)
    except EvaluationError as error:
        raise EvaluationFailed(str(error)) from None
    for note in report["notes"]:
        click.echo(f"note: {note}", err=True)
    for warning in report["warnings"]:
        click.echo(f"warning: {warning}", err=True)
    click.echo(format_report(report))
    if json_path:
        try:
            write_atomically(json_path, report_as_json(report) + "\n")
        except OutputError as error:
            raise EvaluationFailed(str(error)) from None


def _progress_bar(sequences, total):
    """A bar over the sequences as they are scored, on a terminal."""
    import sys

    from tqdm import tqdm

    return tqdm(sequences, total=total, unit="sequence", leave=False, dynamic_ncols=True,
                disable=total < 2 or not sys.stderr.isatty())


def _coco(gt_path, pred_path, json_path):
    from staf_deploy.evaluation.coco import CocoEvaluationError, evaluate_files, format_report

    try:
        report = evaluate_files(gt_path, pred_path)
    except CocoEvaluationError as error:
        raise EvaluationFailed(str(error)) from None
    click.echo(format_report(report))
    if json_path:
        try:
            write_atomically(json_path, report_as_json(report) + "\n")
        except OutputError as error:
            raise EvaluationFailed(str(error)) from None


if __name__ == "__main__":
    main()
