/// <reference types="vitest" />
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { dirname, join } from "node:path";
import { defineConfig, type Plugin } from "vite";

// The API reference (/docs) is Swagger UI from the swagger-ui-dist package, copied into the
// build beside public/api-docs/init.js: served from the app's origin, offline, under the
// dashboard's Content-Security-Policy (FastAPI's default page loads it from a CDN).
function apiDocs(): Plugin {
  const dist = dirname(createRequire(import.meta.url).resolve("swagger-ui-dist/package.json"));
  return {
    name: "reachassist-api-docs",
    apply: "build",
    generateBundle() {
      for (const file of ["swagger-ui-bundle.js", "swagger-ui.css", "favicon-32x32.png"]) {
        this.emitFile({
          type: "asset",
          fileName: `api-docs/${file}`,
          source: readFileSync(join(dist, file)),
        });
      }
    },
  };
}

// No @vitejs/plugin-react: it does not install beside Vite 7 on Node 20 here; esbuild compiles
// TSX with the automatic JSX runtime (no fast refresh in `npm run dev`, nothing else lost).
export default defineConfig({
  esbuild: { jsx: "automatic" },
  plugins: [apiDocs()],
  build: { outDir: "dist", sourcemap: true, chunkSizeWarningLimit: 800 },
  server: {
    proxy: { "/api": { target: "http://127.0.0.1:8000", ws: true } },
  },
  test: { environment: "jsdom", include: ["src/**/*.test.ts", "src/**/*.test.tsx"] },
});
