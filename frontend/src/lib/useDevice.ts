// The registry's entry of a device (GET /devices): its measures, signals and words, which the
// pages render a device's results and live status from. Fetched once and shared (the list is
// fixed for a release; only its units-in-use change, which these pages do not read), so that
// opening a live page from the dashboard makes no extra request beside the viewer's.
import { useEffect, useState } from "react";
import { api, errorMessage, tokenStore, type Device } from "../api/client";

let devices: Promise<Device[]> | null = null;
let fetchedWith: string | null = null;  // the sign-in it was fetched for: another user's is refetched

/** The devices, fetched on first use (the dashboard's shell asks once signed in). */
export function loadDevices(): Promise<Device[]> {
  const token = tokenStore.get();
  if (token !== fetchedWith) devices = null;
  fetchedWith = token;
  if (!devices) {
    devices = api.GET("/api/v1/devices").then(({ data, error }) => {
      if (!data) {
        devices = null;  // try again next time
        throw new Error(errorMessage(error, "The devices could not be loaded"));
      }
      return data;
    });
  }
  return devices;
}

export function useDevice(kind: string | undefined, onError?: (message: string) => void): Device | null {
  const [list, setList] = useState<Device[] | null>(null);
  useEffect(() => {
    let live = true;
    loadDevices().then((d) => { if (live) setList(d); }).catch((e: Error) => onError?.(e.message));
    return () => { live = false; };
  }, []);  // eslint-disable-line react-hooks/exhaustive-deps
  return list?.find((d) => d.id === kind) ?? null;
}
