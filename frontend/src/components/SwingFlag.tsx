/** The amber flag of a session whose assisted trials (laps) swung between good and poor from
 * one to the next: the assistance did not settle (the results page says so in its summary). */
export function SwingFlag({ noun }: { noun: string }) {
  return (
    <span
      className="flag-swing"
      data-testid="swing-flag"
      title={`The assisted ${noun}s swung between good and poor from one to the next: the assistance did not settle. The session's results say more.`}
    >
      swinging
    </span>
  );
}
