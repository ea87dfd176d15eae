"""The experiment report: one self-contained HTML page (PNGs embedded as base64, inline CSS, no
external links) and a Markdown twin (PNGs written beside it), from the same document.

The document is a list of blocks (headings, paragraphs, tables, figures) built once from the
runs' assessments and rendered twice, so the two files always say the same thing.
"""

from __future__ import annotations

import base64
import html
import json
import platform
import subprocess
from dataclasses import dataclass
from pathlib import Path

import cv2
import matplotlib
import numpy as np

import vcrn
from vcrn.config import config_keys
from vcrn.evaluation import plots
from vcrn.evaluation.assessment import (
    MIN_OBJECT_REFERENCES,
    MIN_PR1_REFERENCES,
    PR1_AFTER_MARGIN_M,
    RATIO_TARGET,
    RunAssessment,
)
from vcrn.evaluation.position_errors import ReferenceRow
from vcrn.navigation.config import CONFIG_FILE, load_config
from vcrn.navigation.kinds import OBJECT_KINDS

PAPER_REFERENCES = (
    # (reference, position, plain VO error there, network before, network after), cm
    ("first PR1", 45, 27.1, None, 9.4),
    ("object (PR2)", 51, 43.6, 16.7, 8.7),
    ("second PR1", 57, 51.8, None, 14.2),
)
PAPER_COSTS = {"vo_ms": 271.3, "reference_ms": 37.0, "ratio": 0.136}
CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1180px; color: #222; line-height: 1.45; padding: 0 1em; }
h1 { border-bottom: 2px solid #1f77b4; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
table { border-collapse: collapse; margin: .8em 0 1.2em; font-size: 14px; }
th, td { border: 1px solid #ccc; padding: 4px 10px; text-align: right; }
th { background: #eef3f8; }
td:first-child, th:first-child { text-align: left; }
tr:nth-child(even) td { background: #fafafa; }
img { max-width: 100%; border: 1px solid #ddd; margin: .5em 0; }
.ok { color: #1a7f37; font-weight: bold; } .fail { color: #c62828; font-weight: bold; }
.note { color: #555; font-size: 14px; }
"""


@dataclass
class Heading:
    text: str
    level: int = 2


@dataclass
class Paragraph:
    text: str


@dataclass
class Table:
    columns: list[str]
    rows: list[list[str]]


@dataclass
class Figure:
    path: Path  # the PNG, written beside the report
    caption: str


Block = Heading | Paragraph | Table | Figure


def cm(v: float | None) -> str:
    """Metres as centimetres with one decimal, '-' where unknown."""
    return "-" if v is None or not np.isfinite(v) else f"{100 * v:.1f}"


def ms(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def verdict(ok: bool | None) -> str:
    """The word the tables use for a target (HTML/Markdown colour it)."""
    return "n/a" if ok is None else ("MET" if ok else "NOT MET")


def paper_references(rows: list[ReferenceRow]) -> dict[str, ReferenceRow]:
    """Our references that play the paper's three roles: the first accepted PR1, the first accepted
    object reference, and the first PR1 of the next pass (at least 2 positions after the previous
    accepted PR1)."""
    pr1 = [r for r in rows if r.kind == "PR1"]
    chosen: dict[str, ReferenceRow] = {}
    if pr1:
        chosen["first PR1"] = pr1[0]
        second = next((b for a, b in zip(pr1, pr1[1:], strict=False) if b.position - a.position >= 2), None)
        if second is not None:
            chosen["second PR1"] = second
    obj = next((r for r in rows if r.kind in OBJECT_KINDS), None)
    if obj is not None:
        chosen["object (PR2)"] = obj
    return chosen


def versions() -> dict[str, str]:
    """Versions of what produced the figures, and the git commit when in a checkout."""
    out = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "matplotlib": matplotlib.__version__,
        "vcrn": vcrn.__version__,
        "platform": platform.platform(),
    }
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=Path(vcrn.__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        if commit.returncode == 0 and commit.stdout.strip():
            out["git commit"] = commit.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def write_plots(
    runs: list[RunAssessment], out: Path, backdrop: plots.Backdrop | None = None
) -> dict[str, list[Figure]]:
    """Draw every run's figures into ``out``, the top views over ``backdrop`` where one is given;
    returns them per run name."""
    figures: dict[str, list[Figure]] = {}
    for run in runs:
        figs = []
        if run.evaluation is not None:
            if run.kind == "survey":
                path = out / f"survey_error_{run.name}.png"
                plots.plot_survey_error(run, path)
                figs.append(
                    Figure(path, f"{run.name}: survey error with the points it formed (paper Fig. 9b)")
                )
            else:
                path = out / f"error_{run.name}.png"
                plots.plot_error_vs_position(run, path)
                figs.append(
                    Figure(path, f"{run.name}: error vs position, plain VO and network (paper Fig. 10/12)")
                )
        if run.gt_w1 is not None or len(run.estimate_w1):
            path = out / f"trajectories_{run.name}.png"
            plots.plot_trajectories(run, path, backdrop)
            figs.append(Figure(path, f"{run.name}: trajectories over the scene (paper Fig. 9a/11a)"))
        figures[run.name] = figs
    return figures


def build_document(
    runs: list[RunAssessment], figures: dict[str, list[Figure]], settings: dict[str, str]
) -> list[Block]:
    """The report's blocks: headline, paper comparison, costs, each run, configuration."""
    working = [r for r in runs if r.kind == "inspection"]
    doc: list[Block] = [Heading("vcrn: the paper's experiment, reproduced", 1)]
    doc += _headline(working)
    doc += _paper_comparison(working)
    doc += _costs(runs)
    for run in runs:
        doc += _run_section(run, figures.get(run.name, []))
    doc.append(Heading("Configuration and versions"))
    doc.append(Table(["setting", "value"], [[k, str(v)] for k, v in settings.items()]))
    doc.append(Table(["software", "version"], [[k, v] for k, v in versions().items()]))
    used = next((r for r in runs if (r.result / CONFIG_FILE).is_file()), None)
    if used is not None:
        keys = config_keys(load_config(used.result / CONFIG_FILE))
        doc.append(Paragraph(f"Configuration (the {CONFIG_FILE} of run {used.name}):"))
        doc.append(Table(["key", "value", "meaning"], [[k, str(v), m] for k, (v, m) in keys.items()]))
    return doc


def _headline(working: list[RunAssessment]) -> list[Block]:
    blocks: list[Block] = [Heading("Headline: the experiment targets per working run")]
    rows = []
    for run in working:
        t = run.targets
        net, vo, n = run.rms_after_first_reference()
        if t is None:
            rows.append([run.name, "-", "-", "-", "-", "-", "n/a"])
            continue
        rows.append(
            [
                run.name,
                str(n),
                cm(net),
                cm(vo),
                "-" if t.ratio is None else f"{t.ratio:.2f} ({verdict(t.ratio_ok)})",
                f"{t.pr1_references} PR1, {t.object_references} object ({verdict(t.references_ok)})",
                verdict(t.hold),
            ]
        )
    blocks.append(
        Paragraph(
            f"Targets: over the positions from the first accepted PR1 or object reference on (the start "
            f"link does not count), the network's RMS position error in WCS1 is at most {RATIO_TARGET}x "
            f"that of plain VO on the same frames (plain VO anchored at the true start pose); at least "
            f"{MIN_PR1_REFERENCES} accepted PR1 references and {MIN_OBJECT_REFERENCES} accepted object "
            f"reference. Computed from the results below."
        )
    )
    blocks.append(
        Table(
            [
                "run",
                "positions",
                "network RMS (cm)",
                "plain VO RMS (cm)",
                "ratio",
                "accepted references",
                "targets",
            ],
            rows,
        )
    )
    return blocks


def _paper_comparison(working: list[RunAssessment]) -> list[Block]:
    rows = [
        ["paper (trajectory 2)", name, str(k), f"{vo:.1f}", "-" if b is None else f"{b:.1f}", f"{after:.1f}"]
        for name, k, vo, b, after in PAPER_REFERENCES
    ]
    for run in working:
        if run.evaluation is None:
            continue
        chosen = paper_references(run.evaluation.references)
        for name, *_ in PAPER_REFERENCES:
            r = chosen.get(name)
            if r is None:
                rows.append([f"vcrn {run.name}", name, "none accepted", "-", "-", "-"])
            else:
                errors = [cm(r.vo_error_m), cm(r.before_m), cm(r.after_m)]
                rows.append([f"vcrn {run.name}", f"{name} ({r.kind})", str(r.position), *errors])
    return [
        Heading("Beside the paper: errors at the references"),
        Paragraph(
            "Errors in cm, unaligned, against ground truth: plain VO at that position, the network just "
            "before the reference (the last position estimated without it) and just after it (the "
            "position at which it is applied; SPS frame for an object reference, WCS1 for a PR1). Our "
            "rows: the first accepted PR1, the first accepted object reference, and the first PR1 of "
            "the next pass (2 or more positions after the previous accepted PR1)."
        ),
        Table(["source", "reference", "position", "plain VO there", "network before", "network after"], rows),
    ]


COST_COLUMNS = [
    "source",
    "VO per position",
    "per reference",
    "per reference (CPU)",
    "per recognition",
    "reference / VO",
]


def _costs(runs: list[RunAssessment]) -> list[Block]:
    rows = [
        [
            "paper",
            f"{PAPER_COSTS['vo_ms']:.1f}",
            f"{PAPER_COSTS['reference_ms']:.1f}",
            "-",
            "-",
            f"{100 * PAPER_COSTS['ratio']:.1f} %",
        ]
    ]
    for run in runs:
        c = run.costs
        recognition = c.per_kind.get("recognition", {}).get("median_ms")
        ratio = c.reference_to_vo_ratio
        rows.append(
            [
                f"vcrn {run.name}",
                ms(c.vo_ms_median),
                ms(c.reference_ms_median),
                ms(c.reference_cpu_ms_median),
                ms(recognition),
                "-" if ratio is None else f"{100 * ratio:.1f} %",
            ]
        )
    return [
        Heading("Costs"),
        Paragraph(
            "Medians in ms on this machine: VO per position, one reference attempt (PR1, PR2 or start "
            "link: search, match, registration) in wall-clock and in CPU time (steadier on a shared "
            "machine), one "
            "recognition attempt, and the reference cost as a share of the VO cost (paper: 37 ms / "
            "271.3 ms = 13.6 %)."
        ),
        Table(COST_COLUMNS, rows),
    ]


def _run_section(run: RunAssessment, figures: list[Figure]) -> list[Block]:
    s = run.summary
    blocks: list[Block] = [Heading(f"Run {run.name} ({run.kind})")]
    blocks.append(
        Paragraph(
            f"{s.get('positions', '?')} positions, {s.get('distance_m', 0):.1f} m flown, linked to WCS1 "
            f"by: {s.get('linked') or 'never'}; {s.get('positions_in_wcs1', '?')} positions in WCS1, "
            f"{s.get('positions_in_sps', '?')} in the SPS frame; VO failures: {s.get('vo_failures', '?')}. "
            f"Result folder: {run.result}."
        )
    )
    for text in run.missing:
        blocks.append(Paragraph(f"Missing: {text}."))
    for text in run.notes:
        blocks.append(Paragraph(f"Note: {text}."))
    t = run.targets
    if t is not None:
        ratio = "-" if t.ratio is None else f"{t.ratio:.2f}"
        margin_cm = 100 * PR1_AFTER_MARGIN_M
        rows = [
            [f"RMS ratio <= {RATIO_TARGET}", ratio, verdict(t.ratio_ok)],
            [
                f"accepted PR1 references >= {MIN_PR1_REFERENCES}",
                str(t.pr1_references),
                verdict(t.pr1_references >= MIN_PR1_REFERENCES),
            ],
            [
                f"accepted object references >= {MIN_OBJECT_REFERENCES}",
                str(t.object_references),
                verdict(t.object_references >= MIN_OBJECT_REFERENCES),
            ],
            [
                f"after each PR1: error <= point's true error + {margin_cm:.0f} cm",
                "",
                verdict(t.pr1_after_within_point_error),
            ],
        ]
        blocks.append(Table(["target", "value", "verdict"], rows))
    blocks += figures
    aligned = [
        (label, a)
        for label, a in (("network (WCS1)", run.network_aligned), ("plain VO", run.plain_vo_aligned))
        if a is not None
    ]
    if aligned:
        blocks.append(Paragraph("With SE(3) Umeyama alignment (for comparison with the literature), cm:"))
        blocks.append(
            Table(
                ["estimate", "positions", "APE RMSE", "APE mean", "APE max", "RPE RMSE (1 position)"],
                [
                    [label, str(a.ape.n), cm(a.ape.rmse), cm(a.ape.mean), cm(a.ape.max), cm(a.rpe.rmse)]
                    for label, a in aligned
                ],
            )
        )
    blocks += _reference_tables(run)
    return blocks


def _reference_tables(run: RunAssessment) -> list[Block]:
    blocks: list[Block] = []
    counts = run.summary.get("references", {})
    if counts:
        rows = []
        for kind, c in counts.items():
            k = run.costs.per_kind.get(kind, {})
            rows.append([kind, str(c.get("accepted", 0)), str(c.get("rejected", 0)), ms(k.get("median_ms"))])
        blocks.append(Paragraph("Reference attempts (accepted and rejected) and their median cost:"))
        blocks.append(Table(["kind", "accepted", "rejected", "median ms"], rows))
    if run.evaluation is not None and run.evaluation.references:
        blocks.append(
            Paragraph("Accepted references, errors in cm (point error: the stored point's own true error):")
        )
        rows = [
            [
                str(r.position),
                r.kind,
                "-" if r.point_id is None else str(r.point_id),
                cm(r.vo_error_m),
                cm(r.before_m),
                cm(r.after_m),
                cm(run.point_error(r.point_id)),
            ]
            for r in run.evaluation.references
        ]
        columns = ["position", "kind", "point", "plain VO there", "before", "after", "point error"]
        blocks.append(Table(columns, rows))
    own = [p for p in run.points if p.run == run.name]
    if own:
        blocks.append(Paragraph("Reference points this run formed: predicted sigma and true error, cm:"))
        rows = [
            [str(p.point_id), p.kind, str(p.position), p.object_id or "-", cm(p.sigma_m), cm(p.error_m)]
            for p in own
        ]
        blocks.append(Table(["point", "kind", "position", "object", "predicted sigma", "true error"], rows))
    return blocks


def render_html(doc: list[Block], title: str) -> str:
    """One self-contained page: inline CSS, images as data URIs, no external references."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>",
    ]
    for block in doc:
        if isinstance(block, Heading):
            parts.append(f"<h{block.level}>{html.escape(block.text)}</h{block.level}>")
        elif isinstance(block, Paragraph):
            cls = ' class="note"' if block.text.startswith(("Missing:", "Note:")) else ""
            parts.append(f"<p{cls}>{html.escape(block.text)}</p>")
        elif isinstance(block, Table):
            head = "".join(f"<th>{html.escape(c)}</th>" for c in block.columns)
            body = "".join("<tr>" + "".join(_html_cell(c) for c in row) + "</tr>" for row in block.rows)
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        else:
            data = base64.b64encode(block.path.read_bytes()).decode("ascii")
            parts.append(
                f'<figure><img alt="{html.escape(block.caption)}" src="data:image/png;base64,{data}">'
                f'<figcaption class="note">{html.escape(block.caption)}</figcaption></figure>'
            )
    parts.append("</body></html>")
    return "\n".join(parts)


def _html_cell(text: str) -> str:
    escaped = html.escape(text)
    for word, cls in (("NOT MET", "fail"), ("MET", "ok")):
        if word in text:
            return f'<td><span class="{cls}">{escaped}</span></td>'
    return f"<td>{escaped}</td>"


def render_markdown(doc: list[Block], base: Path) -> str:
    """The Markdown twin; figures are linked relative to ``base`` (the report's folder)."""
    lines: list[str] = []
    for block in doc:
        if isinstance(block, Heading):
            lines += ["#" * block.level + " " + block.text, ""]
        elif isinstance(block, Paragraph):
            lines += [block.text, ""]
        elif isinstance(block, Table):
            lines.append("| " + " | ".join(_md_cell(c) for c in block.columns) + " |")
            lines.append("|" + "|".join("---" for _ in block.columns) + "|")
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in block.rows]
            lines.append("")
        else:
            lines += [f"![{block.caption}]({block.path.relative_to(base).as_posix()})", ""]
    return "\n".join(lines)


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def write_report(
    runs: list[RunAssessment],
    out: Path,
    settings: dict[str, str],
    title: str = "vcrn report",
    backdrop: plots.Backdrop | None = None,
) -> tuple[Path, Path]:
    """Write the plots, ``report.html`` and ``report.md`` into ``out``; returns the two reports."""
    out.mkdir(parents=True, exist_ok=True)
    figures = write_plots(runs, out, backdrop)
    doc = build_document(runs, figures, settings)
    html_path, md_path = out / "report.html", out / "report.md"
    html_path.write_text(render_html(doc, title), encoding="utf-8")
    md_path.write_text(render_markdown(doc, out), encoding="utf-8")
    return html_path, md_path


def write_evaluation(
    runs: list[RunAssessment], out: Path, settings: dict[str, str], backdrop: plots.Backdrop | None = None
) -> tuple[Path, Path]:
    """``evaluation.json``, the plots and the two reports into ``out``."""
    (out / "evaluation.json").write_text(json.dumps({r.name: r.as_json() for r in runs}, indent=2))
    return write_report(runs, out, settings, backdrop=backdrop)
