/// <reference types="vitest" />
import { defineConfig } from "vite";

// No @vitejs/plugin-react: it does not install beside Vite 7 on Node 20 here; esbuild compiles
// TSX with the automatic JSX runtime (no fast refresh in `npm run dev`, nothing else lost).
export default defineConfig({
  esbuild: { jsx: "automatic" },
  build: { outDir: "dist", sourcemap: true, chunkSizeWarningLimit: 800 },
  server: {
    proxy: { "/api": { target: "http://127.0.0.1:8000", ws: true } },
  },
  test: { environment: "jsdom", include: ["src/**/*.test.ts", "src/**/*.test.tsx"] },
});
