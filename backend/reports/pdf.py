"""The PDF reports (ReportLab): A4, embedded fonts (DejaVu Sans, TrueType), the patient's
identification and "page i of n" on every page, a signature line."""

from __future__ import annotations

import functools
import io
import json
from collections.abc import Sequence
from datetime import UTC, datetime, tzinfo
from pathlib import Path
from typing import Any

from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import ParagraphStyle
from reportlab.lib.units import mm
from reportlab.pdfbase import pdfmetrics
from reportlab.pdfbase.ttfonts import TTFont
from reportlab.pdfgen.canvas import Canvas
from reportlab.platypus import (
    Image,
    KeepTogether,
    PageBreak,
    Paragraph,
    SimpleDocTemplate,
    Spacer,
    Table,
    TableStyle,
)

from backend.devices.registry import device, devices
from backend.reports import plots
from backend.reports.data import (
    ChangeRow,
    Column,
    PatientInfo,
    PatientProgress,
    SessionData,
    SessionInfo,
    cell,
    columns,
)
from backend.reports.profiles import report_of
from backend.reports.summary import LEVEL_WORDS, Summary, amount, stop_words, summarise
from backend.schemas.assessment import accepted_date
from backend.vocabulary.kinds import ChangeStatus, SessionStatus

FONT, BOLD = "DejaVuSans", "DejaVuSans-Bold"
MARGIN = 16 * mm
WIDTH = A4[0] - 2 * MARGIN


@functools.cache
def register_fonts() -> None:
    """DejaVu Sans from matplotlib's own font files (always installed beside it): a TrueType
    font is embedded (subset) in the PDF, unlike the 14 standard PDF fonts."""
    import matplotlib

    ttf = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
    pdfmetrics.registerFont(TTFont(FONT, str(ttf / "DejaVuSans.ttf")))
    pdfmetrics.registerFont(TTFont(BOLD, str(ttf / "DejaVuSans-Bold.ttf")))


def _styles() -> dict[str, ParagraphStyle]:
    register_fonts()
    base = ParagraphStyle("body", fontName=FONT, fontSize=9.5, leading=12.5)
    return {
        "body": base,
        "small": ParagraphStyle("small", parent=base, fontSize=8, leading=10),
        "h1": ParagraphStyle("h1", parent=base, fontName=BOLD, fontSize=15, leading=19),
        # a heading never ends a page: it goes with what follows it
        "h2": ParagraphStyle(
            "h2",
            parent=base,
            fontName=BOLD,
            fontSize=11.5,
            leading=15,
            spaceBefore=8,
            keepWithNext=1,
        ),
        # a table cell breaks between words, never inside one ("tri al"): the columns are
        # sized to their longest word (_fit_widths)
        "cell": ParagraphStyle("cell", parent=base, fontSize=7, leading=8.5, splitLongWords=0),
        "head": ParagraphStyle(
            "head", parent=base, fontName=BOLD, fontSize=7, leading=8.5, splitLongWords=0
        ),
    }


def _esc(s: object) -> str:
    return str(s).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _when(d: datetime | None, zone: tzinfo) -> str:
    """A time as the clinic reads it, in its time zone, named: "25 Dec 2026, 09:30 CET"."""
    if d is None:
        return "-"
    d = (d if d.tzinfo else d.replace(tzinfo=UTC)).astimezone(zone)
    return f"{d.day} {d:%b %Y, %H:%M %Z}"


def _day(d: datetime) -> str:
    """An assessment's day as the therapist entered it ("25 Nov 2026"): the day it is stored
    under, whatever the clinic's zone (a day entered is that day's start, UTC)."""
    return f"{d.day} {d:%b} {d.year:04d}"


class _NumberedCanvas(Canvas):  # type: ignore[misc]  # ReportLab ships no types
    """Draws "page i of n" and the running header once every page is known."""

    def __init__(self, *args: Any, header: str = "", **kwargs: Any) -> None:
        # the canvas's own starting font too, or Helvetica (not embedded) enters every page
        if kwargs.get("initialFontName") is None:
            kwargs["initialFontName"] = FONT
        super().__init__(*args, **kwargs)
        self._pages: list[dict[str, Any]] = []
        self._header = header

    def showPage(self) -> None:  # noqa: N802 - ReportLab's name
        self._pages.append(dict(self.__dict__))
        self._startPage()

    def save(self) -> None:
        n = len(self._pages)
        for i, state in enumerate(self._pages, start=1):
            self.__dict__.update(state)
            self.setFont(FONT, 7.5)
            self.setFillColor(colors.grey)
            self.drawString(MARGIN, A4[1] - 10 * mm, self._header)
            self.drawRightString(A4[0] - MARGIN, 9 * mm, f"Page {i} of {n}")
            self.drawString(MARGIN, 9 * mm, "ReachAssist - from sessions on simulated devices")
            super().showPage()
        super().save()


def _build(story: list[Any], header: str, title: str) -> bytes:
    out = io.BytesIO()
    doc = SimpleDocTemplate(
        out,
        pagesize=A4,
        leftMargin=MARGIN,
        rightMargin=MARGIN,
        topMargin=16 * mm,
        bottomMargin=16 * mm,
        title=title,
        author="ReachAssist",
        subject=header,
    )
    doc.build(story, canvasmaker=functools.partial(_NumberedCanvas, header=header))
    return out.getvalue()


def _patient_block(p: PatientInfo, st: dict[str, ParagraphStyle]) -> Table:
    rows = [
        ["Patient", p.display_name, "MRN", p.mrn],
        ["Born", str(p.birth_year), "Sex", p.sex],
        ["Weight", f"{p.weight_kg:.1f} kg", "Height", f"{p.height_cm:.0f} cm"],
        ["Affected side", p.affected_side, "Since onset", f"{p.onset_months} months"],
        ["Diagnosis", p.diagnosis or "-", "Therapist", p.therapist],
    ]
    return _kv_table(rows, st)


def _kv_table(rows: list[list[str]], st: dict[str, ParagraphStyle]) -> Table:
    cells = [
        [Paragraph(_esc(c), st["head"] if j % 2 == 0 else st["small"]) for j, c in enumerate(r)]
        for r in rows
    ]
    t = Table(cells, colWidths=[24 * mm, WIDTH / 2 - 24 * mm, 24 * mm, WIDTH / 2 - 24 * mm])
    t.setStyle(
        TableStyle(
            [
                ("FONT", (0, 0), (-1, -1), FONT, 8),  # Table's default is Helvetica
                ("GRID", (0, 0), (-1, -1), 0.3, colors.lightgrey),
                ("VALIGN", (0, 0), (-1, -1), "TOP"),
                ("BACKGROUND", (0, 0), (0, -1), colors.whitesmoke),
                ("BACKGROUND", (2, 0), (2, -1), colors.whitesmoke),
            ]
        )
    )
    return t


def _column_widths(data: SessionData, cols: Sequence[Column]) -> list[float]:
    """Each column at least as wide as its longest word (a header never breaks inside a word:
    "Complet|ed") and its widest cell, the page's remaining width shared out equally."""
    pad = 7.0  # the cells' left and right padding (pt), and a little air

    def need(c: Column) -> float:
        words = [*c.label.split(), f"({c.unit})" if c.unit else ""]
        head = max(pdfmetrics.stringWidth(w, BOLD, 7) for w in words)
        cells = [pdfmetrics.stringWidth(c.text(t.value(c.name)), FONT, 7) for t in data.trials]
        return float(max(head, *cells, 0.0)) + pad

    register_fonts()
    widths = [need(c) for c in cols]
    spare = WIDTH - sum(widths)
    if spare > 0:
        return [w + spare / len(widths) for w in widths]
    return [w * WIDTH / sum(widths) for w in widths]  # too many columns: shrink alike


def _trial_table(data: SessionData, cols: Sequence[Column], st: dict[str, ParagraphStyle]) -> Table:
    head = [
        Paragraph(_esc(c.label) + (f"<br/>({_esc(c.unit)})" if c.unit else ""), st["head"])
        for c in cols
    ]
    body: list[list[Any]] = []
    marks: list[Any] = []
    for t in data.trials:
        for ch in data.changes:
            if ch.status == ChangeStatus.APPLIED and ch.from_trial == t.index:
                # a setting changed between trials: a row across the table before the first
                # trial it held for
                row = len(body) + 1
                text = f"From here: {ch.label.lower()} {_words_of_change(ch)}, changed by {ch.who}"
                body.append([Paragraph(_esc(text), st["cell"]), *[""] * (len(cols) - 1)])
                marks += [
                    ("SPAN", (0, row), (-1, row)),
                    ("BACKGROUND", (0, row), (-1, row), colors.HexColor("#fff8e1")),
                ]
        body.append([Paragraph(_esc(c.text(t.value(c.name))), st["cell"]) for c in cols])
    table = Table([head, *body], repeatRows=1, colWidths=_column_widths(data, cols))
    table.setStyle(
        TableStyle(
            [
                ("FONT", (0, 0), (-1, -1), FONT, 8),  # Table's default is Helvetica
                ("GRID", (0, 0), (-1, -1), 0.3, colors.lightgrey),
                ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#e3e8ee")),
                ("ROWBACKGROUNDS", (0, 1), (-1, -1), [colors.white, colors.HexColor("#f6f7f9")]),
                ("VALIGN", (0, 0), (-1, -1), "MIDDLE"),
                *marks,
            ]
        )
    )
    return table


def _words_of_change(ch: ChangeRow) -> str:
    """ "3.5 N·m → 2 N·m" of "3.5 N·m → 2 N·m from trial 4" (the row stands before trial 4)."""
    return ch.words.rsplit(" from trial ", 1)[0]


def _changes(data: SessionData, st: dict[str, ParagraphStyle], zone: tzinfo) -> list[Any]:
    """The settings changed during the session, each with who and when."""
    if not data.changes:
        return []
    lines = [f"{ch.label}: {ch.words} ({ch.who}, {_when(ch.at, zone)})" for ch in data.changes]
    return [
        KeepTogether(
            [
                Paragraph("Changed during the session", st["h2"]),
                *[Paragraph(_esc(x), st["small"]) for x in lines],
            ]
        )
    ]


def _legend(cols: Sequence[Column], data: SessionData) -> str:
    """What each column means, from its declaration (and what "% of max" refers to)."""
    s = data.session
    share = report_of(s.device).share_of_max
    labels = [c.label for c in cols]

    def head(c: Column) -> str:  # two columns of one label are told apart by their unit
        unit = f" ({c.unit})" if labels.count(c.label) > 1 and c.unit else ""
        return f"<b>{_esc(c.label + unit)}</b>"

    def text(c: Column) -> str:
        if share is None or c.name != share.name:
            return _esc(c.help)
        # what the share is of, said once, in the column's own sentence
        of = (
            f"the maximum in force for each {s.noun}, which was changed during the session: "
            "see below"
            if any(ch.status == ChangeStatus.APPLIED for ch in data.changes)
            else f"{s.torque_limit:g} {s.torque_unit}"
        )
        return _esc(f"{c.help.rstrip('.')} ({of}).")

    return " ".join(f"{head(c)}: {text(c)}" for c in cols if c.name != "index")


def _image(png: bytes, width: float) -> Image:
    img = Image(io.BytesIO(png))
    ratio = img.imageHeight / img.imageWidth
    img.drawWidth, img.drawHeight = width, width * ratio
    return img


def _trials_done(data: SessionData, noun: str) -> str:
    """``3 of 10 finished``, and the one a stop cut short."""
    text = f"{data.finished} of {data.session.trials_planned} finished"
    return text + (f" ({noun} {data.cut_short} cut short)" if data.cut_short is not None else "")


def _params_text(s: SessionInfo) -> tuple[str, str]:
    """The session's settings in words: the therapist's, and the research ones (the
    appendix's)."""
    infos = device(s.device).params.infos(s.task)
    parts: dict[str, list[str]] = {"clinical": [], "advanced": []}
    for name, info in infos.items():
        if name in s.params:
            parts[info.level].append(f"{info.label}: {info.words(s.params[name])}")
    extra = [k for k in s.params if k not in infos]  # a setting no longer declared: as stored
    parts["advanced"] += [f"{k}: {json.dumps(s.params[k])}" for k in sorted(extra)]
    clinical = _esc("; ".join(parts["clinical"]) or "the task's own")
    return clinical, _esc("; ".join(parts["advanced"]))


def _sign(story: list[Any], st: dict[str, ParagraphStyle]) -> None:
    """The signature lines, kept on one page with the report's last block: a page never holds
    the signature alone."""
    last = story.pop() if story else Spacer(1, 0)
    story.append(KeepTogether([last, _signature(st)]))


def _signature(st: dict[str, ParagraphStyle]) -> KeepTogether:
    t = Table(
        [["", "", ""], ["Therapist's signature", "", "Date"]],
        colWidths=[WIDTH * 0.55, WIDTH * 0.1, WIDTH * 0.35],
        rowHeights=[14 * mm, 6 * mm],
    )
    t.setStyle(
        TableStyle(
            [
                ("FONT", (0, 0), (-1, -1), FONT, 8),  # Table's default is Helvetica
                ("LINEABOVE", (0, 1), (0, 1), 0.8, colors.black),
                ("LINEABOVE", (2, 1), (2, 1), 0.8, colors.black),
                ("FONT", (0, 0), (-1, -1), FONT, 8),
            ]
        )
    )
    return KeepTogether([Spacer(1, 6 * mm), t])


def session_report(data: SessionData, zone: tzinfo) -> bytes:
    """The report of one session: who, what, the trial table, plots, summary, signature."""
    st = _styles()
    s, p = data.session, data.patient
    summary = summarise(data)
    spec = device(s.device)
    r = report_of(s.device)
    noun = r.noun
    title = noun.capitalize()
    cols = columns(s.device)
    clinical = [c for c in cols if c.level == "clinical"]
    advanced = [cols[0], *(c for c in cols if c.level == "advanced")]
    generated = data.generated_at or datetime.now(UTC)
    settings, research = _params_text(s)
    story: list[Any] = [
        Paragraph(f"Session report: {_esc(p.display_name)} (MRN {_esc(p.mrn)})", st["h1"]),
        Paragraph(
            f"Session date {_when(s.started_at or s.created_at, zone)}; "
            f"report generated {_when(generated, zone)}",
            st["small"],
        ),
        Spacer(1, 3 * mm),
        _patient_block(p, st),
        Paragraph("Session", st["h2"]),
        _kv_table(
            [
                [
                    "Device",
                    f"{spec.label} (model {s.device_model_version})",
                    "Task",
                    _task_label(s.device, s.task),
                ],
                [
                    "Controller",
                    f"{_controller_label(s.device, s.controller)} v{s.controller_version}",
                    "Status",
                    stop_words(s.status, s.status_reason),
                ],
                ["Started", _when(s.started_at, zone), "Ended", _when(s.ended_at, zone)],
                [
                    f"{title}s",
                    _trials_done(data, noun),
                    "Simulated profile",
                    f"{s.sim_profile or '-'} (seed {s.seed})",
                ],
            ],
            st,
        ),
        Spacer(1, 2 * mm),
        Paragraph(f"<b>Settings</b>: {settings}.", st["small"]),
        Paragraph("Summary", st["h2"]),
        *[Paragraph(_esc(x), st["body"]) for x in summary.sentences],
        Paragraph(f"{title}s", st["h2"]),
        Paragraph(_legend(clinical, data), st["small"]),
        Spacer(1, 2 * mm),
        _trial_table(data, clinical, st)
        if data.trials
        else Paragraph(f"No {noun} was stored.", st["body"]),
        *_changes(data, st, zone),
    ]
    if data.trials and r.headline is not None:
        story.append(
            KeepTogether(
                [
                    Paragraph(f"Across {noun}s", st["h2"]),
                    _image(plots.across_trials(data.trials, r.headline, r.assistance, noun), WIDTH),
                ]
            )
        )
    rep = data.representative
    if rep is not None and r.trial_plot is not None:
        story += [
            KeepTogether(
                [
                    Paragraph(f"A representative {noun}: {noun} {rep.trial_index}", st["h2"]),
                    Paragraph(_esc(rep.why), st["small"]),
                    _image(r.trial_plot(rep), WIDTH),
                ]
            )
        ]
    _sign(story, st)
    # research detail: an appendix after the signed report, never in a clinician's way
    appendix: list[Any] = [
        Paragraph(
            f"<b>Research settings</b>: {research or 'none'} (settings hash {s.params_hash}).",
            st["small"],
        )
    ]
    if data.trials and len(advanced) > 1:
        appendix += [
            Spacer(1, 2 * mm),
            Paragraph(_legend(advanced, data), st["small"]),
            Spacer(1, 2 * mm),
            _trial_table(data, advanced, st),
        ]
    story += [PageBreak(), Paragraph("Appendix: research detail", st["h2"]), *appendix]
    when = _when(s.started_at or s.created_at, zone)
    header = f"{p.display_name} - MRN {p.mrn} - session {s.id} - {when}"
    return _build(story, header, f"Session {s.id} report - {p.display_name} (MRN {p.mrn})")


def patient_report(progress: PatientProgress, zone: tzinfo) -> bytes:
    """Progress across all of a patient's sessions, beside the therapist-entered scores."""
    st = _styles()
    p = progress.patient
    generated = progress.generated_at or datetime.now(UTC)
    story: list[Any] = [
        Paragraph("Rehabilitation progress report", st["h1"]),
        Paragraph(f"Report generated {_when(generated, zone)}", st["small"]),
        Spacer(1, 3 * mm),
        _patient_block(p, st),
        Paragraph("Sessions", st["h2"]),
    ]
    rows = [
        [
            *("session", "date", "task", "controller", "status", "results"),
            *("main result (mean)", "assistance given (mean)", "how the task went (most often)"),
        ]
    ]
    for sd in progress.sessions:
        sm = summarise(sd)
        r = report_of(sd.session.device)
        rows.append(
            [
                str(sd.session.id),
                _when(sd.session.started_at or sd.session.created_at, zone),
                _task_label(sd.session.device, sd.session.task),
                _controller_label(sd.session.device, sd.session.controller),
                SessionStatus(sd.session.status).words,
                f"{sum(1 for t in sd.trials if t.completed)} of "
                f"{sd.finished} finished {r.noun}s completed",
                _headline_cell(sm),
                _assistance_cell(sd, sm),
                "-" if sm.level is None else f"{sm.level}: {LEVEL_WORDS.get(sm.level, '')}",
            ]
        )
    story.append(
        _grid(rows, st, _fit_widths(rows))
        if progress.sessions
        else Paragraph("No sessions yet.", st["body"])
    )
    story.append(Paragraph("Clinical assessments (therapist-entered)", st["h2"]))
    off_chart = [a for a in progress.assessments if not accepted_date(a.assessed_at)]
    arows = [["date", "instrument", "score", "of", "notes"]] + [
        [
            _day(a.assessed_at) + ("" if accepted_date(a.assessed_at) else " *"),
            a.instrument,
            f"{a.score:g}",
            f"{a.max_score:g}",
            a.notes,
        ]
        for a in progress.assessments
    ]
    story.append(
        _grid(arows, st)
        if progress.assessments
        else Paragraph("No assessments entered.", st["body"])
    )
    if off_chart:
        story.append(
            Paragraph(
                f"* {len(off_chart)} assessment(s) carry a date outside 1900 to today and are "
                "not on the chart below: correct the date on the patient's page.",
                st["body"],
            )
        )
    if progress.sessions or progress.assessments:
        story.append(
            KeepTogether(
                [
                    Paragraph("Progress over time", st["h2"]),
                    _image(_progress_plot(progress, zone), WIDTH),
                ]
            )
        )
    _sign(story, st)
    return _build(
        story, f"{p.display_name} - MRN {p.mrn} - progress report", f"Progress of {p.mrn}"
    )


def _controller_label(kind: str, controller: str) -> str:
    """The controller's name as the dashboard shows it: "FASF-AAN (...)" without the detail."""
    try:
        return device(kind).controller(controller).label.split(" (")[0]
    except ValueError:
        return controller


def _fit_widths(rows: Sequence[Sequence[str]]) -> list[float]:
    """Column widths for a grid of text: each at least its longest word (bold in the header
    row), the rest of the page's width shared out equally; shrunk alike if they cannot fit."""
    register_fonts()
    pad = 7.0
    n = len(rows[0])
    need = [0.0] * n
    for i, row in enumerate(rows):
        font = BOLD if i == 0 else FONT
        for k, text in enumerate(row):
            for word in _excerpt(text).split() or [""]:
                need[k] = max(need[k], pdfmetrics.stringWidth(word, font, 7) + pad)
    spare = WIDTH - sum(need)
    if spare > 0:
        return [w + spare / n for w in need]
    return [w * WIDTH / sum(need) for w in need]


def _task_label(kind: str, task: str) -> str:
    try:
        return device(kind).task(task).label
    except ValueError:
        return task


def _headline_cell(sm: Summary) -> str:
    c = sm.headline
    if c is None or sm.mean is None:
        return "-"
    return f"{c.label}: {amount(sm.mean, c)}"


def _assistance_cell(sd: SessionData, sm: Summary) -> str:
    """The mean share of the maximum where the device has one, else its mean forces."""
    if sm.mean_share_pct is not None:
        return f"{sm.mean_share_pct:.1f} % of max"
    r = report_of(sd.session.device)
    assisted = [t for t in sd.trials if t.kind == "assisted"]
    parts = []
    for c in r.assistance if r.share_of_max is None else ():
        xs = [v for v in (t.number(c.name) for t in assisted) if v is not None]
        if xs:
            parts.append(f"{c.label}: {cell(sum(xs) / len(xs), c.fmt)} {c.unit}")
    return "; ".join(parts) or "-"


def _progress_plot(progress: PatientProgress, zone: tzinfo) -> bytes:
    """A panel per device the patient trained on (its headline measure), then the assistance as
    % of the maximum beside the clinical scores."""
    panels: list[plots.Panel] = []
    share: list[tuple[Sequence[SessionData], Column]] = []
    for spec in devices():
        mine = [sd for sd in progress.sessions if sd.session.device == spec.kind]
        r = report_of(spec.kind)
        if not mine or r.headline is None:
            continue
        words = f"{r.headline.label} per {r.noun} ({spec.label.lower()} sessions)"
        panels.append((mine, r.headline, words))
        if r.share_of_max is not None:
            share.append((mine, r.share_of_max))
    charted = [a for a in progress.assessments if accepted_date(a.assessed_at)]
    return plots.progress(panels, share, charted, zone)


#: the most text a table cell shows (a row must fit on a page: a longer note is in the record)
CELL_CHARS = 300


def _excerpt(text: str) -> str:
    return text if len(text) <= CELL_CHARS else text[: CELL_CHARS - 1].rstrip() + "…"


def _grid(
    rows: Sequence[Sequence[str]],
    st: dict[str, ParagraphStyle],
    widths: Sequence[float] | None = None,
) -> Table:
    cells = [
        [Paragraph(_esc(_excerpt(c)), st["head"] if i == 0 else st["cell"]) for c in r]
        for i, r in enumerate(rows)
    ]
    t = Table(cells, repeatRows=1, colWidths=widths or [WIDTH / len(rows[0])] * len(rows[0]))
    t.setStyle(
        TableStyle(
            [
                ("FONT", (0, 0), (-1, -1), FONT, 8),  # Table's default is Helvetica
                ("GRID", (0, 0), (-1, -1), 0.3, colors.lightgrey),
                ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#e3e8ee")),
                ("VALIGN", (0, 0), (-1, -1), "MIDDLE"),
            ]
        )
    )
    return t
