// A patient's progress by session date: one point per session (its mean score and mean
// assistance), the sessions that did not complete marked as such, and the therapist's ARAT and
// WMFT on the same time axis.
import { useMemo } from "react";
import type { Assessment, Device } from "../api/client";
import { STATUS_WORDS } from "../lib/format";
import { explained, measure, range } from "../lib/measures";
import type { PatientProgress } from "../lib/queries";
import { Chart, type Series } from "./Chart";

const DAY_S = 86_400;
const seconds = (iso: string) => new Date(iso).getTime() / 1000;

type Point = PatientProgress["sessions"][number];

export function ProgressByDate({
  progress,
  assessments,
  devices,
}: {
  progress: PatientProgress;
  assessments: Assessment[];
  devices: Device[];
}) {
  const view = useMemo(() => {
    const scored = progress.sessions.filter((p) => p.trials_done > 0);
    const times = [
      ...scored.map((p) => seconds(p.when)),
      ...assessments.filter((a) => a.status === "current").map((a) => seconds(a.assessed_at)),
    ];
    if (!times.length) return null;
    const lo = Math.min(...times),
      hi = Math.max(...times);
    // at least a week in view: one date alone, or a few within a day, read on a date axis
    const pad = Math.max(3.5 * DAY_S, (hi - lo) * 0.05);
    const xRange: [number, number] = [lo - pad, hi + pad];
    const perDevice = devices.flatMap((d) => {
      const mine = scored.filter((p) => p.device === d.id).sort((a, b) => a.when.localeCompare(b.when));
      const head = measure(d, d.summary_measure);
      if (!mine.length || !head) return [];
      const ended = (p: Point) => p.status === "completed";
      const x = mine.map((p) => seconds(p.when));
      const series: Series[] = [
        {
          label: `${head.label}, completed`,
          values: mine.map((p) => (ended(p) ? p.headline_mean : null)),
          color: "#1565c0",
          unit: head.unit,
          points: true,
        },
        {
          label: `${head.label}, ended early`,
          values: mine.map((p) => (ended(p) ? null : p.headline_mean)),
          color: "#c62828",
          unit: head.unit,
          line: false,
          pointSize: 11,
          hollow: true,
        },
      ];
      const share = mine.some((p) => p.assistance_pct != null);
      if (share)
        series.push({
          label: "Assistance",
          values: mine.map((p) => p.assistance_pct),
          color: "#6a1b9a",
          unit: "% of max",
          axis: 1,
          dash: true,
          points: true,
        });
      return [{ d, head, x, series, share, mine, values: mine.map((p) => p.headline_mean) }];
    });
    const shown = assessments
      .filter((a) => a.status === "current")
      .sort((a, b) => a.assessed_at.localeCompare(b.assessed_at));
    const scores = {
      x: shown.map((a) => seconds(a.assessed_at)),
      series: [
        // the ARAT hollow and larger, the WMFT filled and smaller: one never hides the other
        {
          label: "ARAT (of 57)",
          values: shown.map((a) => (a.instrument === "ARAT" ? a.score : null)),
          color: "#2e7d32",
          line: false,
          pointSize: 13,
          hollow: true,
        },
        {
          label: "WMFT (of 75)",
          values: shown.map((a) => (a.instrument === "WMFT" ? a.score : null)),
          color: "#ef6c00",
          line: false,
          pointSize: 7,
        },
      ] as Series[],
    };
    return { xRange, perDevice, scores };
  }, [progress, assessments, devices]);

  if (!view) return <p className="muted">No results yet.</p>;
  return (
    <div className="charts by-date">
      {view.perDevice.map(({ d, head, x, series, share, mine, values }) => (
        <div key={d.id}>
          <Chart
            testId={`patient-${head.name}-chart`}
            title={`${head.label} and assistance by session date, ${d.label.toLowerCase()}`}
            x={x}
            xLabel="session date"
            timeX
            xRange={view.xRange}
            yLabel={head.unit ? `${head.label} (${head.unit})` : head.label}
            yRange={range(head, values)}
            y2Label={share ? "assistance (% of max)" : undefined}
            y2Range={share ? [0, 100] : undefined}
            explain={`${explained(head)} Hollow red: a session that ended early (stopped, e-stopped or failed).`}
            series={series}
          />
          <ul className="visually-hidden" aria-label={`${d.label} sessions by date`}>
            {mine.map((p) => (
              <li key={p.session_id}>
                {p.when.slice(0, 10)}: {STATUS_WORDS[p.status] ?? p.status}, {head.label}{" "}
                {p.headline_mean?.toFixed(2) ?? "—"}, {p.trials_completed} of {p.trials_done} completed
              </li>
            ))}
          </ul>
        </div>
      ))}
      <Chart
        testId="patient-assessments-chart"
        title="ARAT and WMFT by date"
        x={view.scores.x}
        xLabel="assessment date"
        timeX
        xRange={view.xRange}
        yLabel="score (points)"
        yRange={[0, 75]}
        explain="ARAT 0-57 (hollow green), WMFT functional ability 0-75 (filled orange), as entered by the therapist; on the same dates as the sessions above."
        series={view.scores.series}
      />
    </div>
  );
}
