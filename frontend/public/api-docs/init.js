// The API reference page (/docs): Swagger UI, served from this origin with the bundle the
// dashboard's build copies beside this file (no CDN, no inline script: the page's CSP holds).
window.ui = SwaggerUIBundle({
  url: "/api/v1/openapi.json",
  dom_id: "#swagger-ui",
  deepLinking: true,
  // a token given under "Authorize" stays in this page's memory, never in the browser's storage
  persistAuthorization: false,
});
