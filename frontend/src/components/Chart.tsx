// A uPlot line chart that follows its container's width.
import { useEffect, useRef } from "react";
import uPlot from "uplot";
import "uplot/dist/uPlot.min.css";
import { timeZone } from "../lib/format";

export type Series = {
  label: string;
  values: (number | null)[];
  color: string;
  unit?: string;
  axis?: 0 | 1;
  dash?: boolean;
  points?: boolean;
  /** false: markers only (one point per date, no line between them) */
  line?: boolean;
  /** the marker's diameter (px) and whether it is filled (a hollow larger marker shows one beneath it) */
  pointSize?: number;
  hollow?: boolean;
};

type Props = {
  title: string;
  x: number[];
  xLabel: string;
  series: Series[];
  yLabel: string;
  y2Label?: string;
  height?: number;
  testId?: string;
  integerX?: boolean;
  /** the y axis's fixed range (a score's declared scale); otherwise from 0 when every value is >= 0 */
  yRange?: [number, number];
  /** the second axis's fixed range (a share: 0-100 %) */
  y2Range?: [number, number];
  /** a one-line explanation of what the chart shows, under its title */
  explain?: string;
  /** x is a date and time (Unix seconds): the axis shows dates */
  timeX?: boolean;
  /** the x axis's range (charts that share a time axis) */
  xRange?: [number, number];
};

const DAY = 86_400;
/** the steps of a date axis (s): a day, two, a week, two, a month (30 days), a quarter, a year */
const DAY_STEPS = [DAY, 2 * DAY, 7 * DAY, 14 * DAY, 30 * DAY, 91 * DAY, 365 * DAY];
const dayLabels = (_u: uPlot, splits: number[]) =>
  splits.map((s) =>
    new Date(s * 1000).toLocaleDateString(undefined, { day: "numeric", month: "short", timeZone: timeZone() }),
  );

export function Chart({
  title,
  x,
  xLabel,
  series,
  yLabel,
  y2Label,
  height = 240,
  testId,
  integerX = false,
  yRange,
  y2Range,
  explain,
  timeX = false,
  xRange,
}: Props) {
  const box = useRef<HTMLDivElement>(null);
  useEffect(() => {
    const el = box.current;
    if (!el) return;
    const primary = series.filter((s) => !s.axis).flatMap((s) => s.values);
    const nonNegative = primary.length > 0 && primary.every((v) => v == null || v >= 0);
    const opts: uPlot.Options = {
      width: Math.max(300, el.clientWidth),
      height,
      scales: {
        x: { time: timeX, ...(xRange ? { range: xRange } : {}) },
        // an honest axis: a score on its declared scale; a size (distance, force) from 0
        ...(yRange
          ? { y: { range: yRange } }
          : nonNegative
            ? {
                y: {
                  range: (_u: uPlot, _min: number, max: number): uPlot.Range.MinMax => [0, max > 0 ? max * 1.05 : 1],
                },
              }
            : {}),
        ...(y2Range ? { y2: { range: y2Range } } : {}),
      },
      axes: [
        {
          label: xLabel,
          ...(integerX ? { incrs: [1, 2, 5, 10, 20, 50, 100] } : {}),
          // a date axis: whole days (never the hours of one), labelled as dates
          ...(timeX ? { incrs: DAY_STEPS, values: dayLabels, space: 70 } : {}),
        },
        { label: yLabel, scale: "y" },
        ...(y2Label ? [{ label: y2Label, scale: "y2", side: 1 as const, grid: { show: false } }] : []),
      ],
      series: [
        { label: xLabel },
        ...series.map((s) => ({
          label: s.unit ? `${s.label} (${s.unit})` : s.label,
          stroke: s.color,
          width: 2,
          scale: s.axis === 1 ? "y2" : "y",
          dash: s.dash ? [6, 4] : undefined,
          ...(s.line === false ? { paths: () => null } : {}),
          points: {
            show: s.line === false || (s.points ?? x.length < 40),
            ...(s.pointSize ? { size: s.pointSize } : {}),
            ...(s.hollow ? { fill: "#fff", width: 2 } : s.line === false ? { fill: s.color } : {}),
          },
        })),
      ],
    };
    const plot = new uPlot(opts, [x, ...series.map((s) => s.values)] as uPlot.AlignedData, el);
    const ro = new ResizeObserver(() => plot.setSize({ width: Math.max(300, el.clientWidth), height }));
    ro.observe(el);
    return () => {
      ro.disconnect();
      plot.destroy();
    };
  }, [x, series, xLabel, yLabel, y2Label, height, integerX, yRange, y2Range, timeX, xRange]);
  return (
    <figure className="chart" data-testid={testId}>
      <figcaption>
        {title}
        {explain ? (
          <span className="hint explain" data-testid="chart-explain">
            {explain}
          </span>
        ) : null}
      </figcaption>
      {x.length === 0 ? <p className="muted">No data yet.</p> : <div ref={box} role="img" aria-label={title} />}
    </figure>
  );
}
