// The registry's entry of a device (GET /devices): its measures, signals and words, which the
// pages render a device's results and live status from.
import { useEffect, useState } from "react";
import { api, errorMessage, type Device } from "../api/client";

export function useDevice(kind: string | undefined, onError?: (message: string) => void): Device | null {
  const [devices, setDevices] = useState<Device[] | null>(null);
  useEffect(() => {
    api.GET("/api/v1/devices").then(({ data, error }) => {
      if (data) setDevices(data);
      else onError?.(errorMessage(error, "The devices could not be loaded"));
    });
  }, []);  // eslint-disable-line react-hooks/exhaustive-deps
  return devices?.find((d) => d.id === kind) ?? null;
}
