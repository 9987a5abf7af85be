/**
 * The dashboard talks to its own service only. The embedded Rerun viewer, left to itself, would
 * also call its vendor's telemetry and a release check on a code-hosting site: wrong on a clinic
 * network (and the page's Content-Security-Policy would refuse them anyway). This makes every
 * fetch and beacon to another origin fail at once, before a request exists.
 */
export function keepRequestsOnThisOrigin(): void {
  const own = window.location.origin;
  const isOwn = (target: string | URL) => new URL(String(target), window.location.href).origin === own;
  const nativeFetch = window.fetch.bind(window);
  window.fetch = (input: RequestInfo | URL, init?: RequestInit) => {
    const target = input instanceof Request ? input.url : input;
    if (!isOwn(target))
      return Promise.reject(new TypeError(`not sent: ${new URL(String(target), own).origin} is not this service`));
    return nativeFetch(input, init);
  };
  if (typeof navigator.sendBeacon === "function") {
    const nativeBeacon = navigator.sendBeacon.bind(navigator);
    navigator.sendBeacon = (url: string | URL, data?: BodyInit | null) =>
      isOwn(url) ? nativeBeacon(url, data) : false;
  }
}
