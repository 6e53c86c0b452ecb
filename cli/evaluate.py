"""staf-eval: PoseTrack AP and MOTA of predictions against ground truth."""

from pathlib import Path

import click

from staf_deploy.evaluation import EvaluationError, evaluate, format_report, report_as_json


class EvaluationFailed(click.ClickException):
    exit_code = 2


@click.command()
@click.option("--gt", "gt_path", required=True,
              help="Ground truth: a PoseTrack 2017/2018 JSON file, or a folder with one per sequence.")
@click.option("--pred", "pred_path", required=True,
              help="Predictions in either format: a file, or a folder with the same file names.")
@click.option("--json", "json_path", default=None, help="Also write every figure to this JSON file.")
@click.option("--no-tracking", is_flag=True, help="Only the pose estimation AP; no MOTA.")
def main(gt_path, pred_path, json_path, no_tracking):
    """Evaluate pose estimation (AP, PCKh@0.5) and tracking (MOTA) the PoseTrack way."""
    try:
        report = evaluate(gt_path, pred_path, tracking=not no_tracking)
    except EvaluationError as error:
        raise EvaluationFailed(str(error)) from None
    click.echo(format_report(report))
    if json_path:
        try:
            Path(json_path).write_text(report_as_json(report) + "\n")
        except OSError as error:
            raise EvaluationFailed(f"cannot write {json_path}: {error}") from None


if __name__ == "__main__":
    main()
