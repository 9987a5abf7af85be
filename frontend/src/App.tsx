import { type ReactNode, useEffect, useRef } from "react";
import { ErrorBoundary, type FallbackProps } from "react-error-boundary";
import { Link, Navigate, NavLink, Route, Routes, useLocation } from "react-router-dom";
import { AuthProvider, rememberPage, useAuth } from "./auth";
import { EmergencyBanner } from "./components/EmergencyBanner";
import { prewarmViewer } from "./components/RerunViewer";
import { setClinicTimeZone } from "./lib/format";
import { devicesQuery, queryClient, useHealth } from "./lib/queries";
import { ChangePasswordPage } from "./pages/ChangePassword";
import { LiveSessionPage } from "./pages/LiveSession";
import { LoginPage } from "./pages/Login";
import { NewSessionPage } from "./pages/NewSession";
import { PatientPage } from "./pages/Patient";
import { PatientFormPage } from "./pages/PatientForm";
import { PatientsPage } from "./pages/Patients";
import { ResultsPage } from "./pages/Results";
import { UsersPage } from "./pages/Users";

/** What a page that failed shows instead (the header and the emergency stop above it stay). */
function PageFailed({ error, resetErrorBoundary }: FallbackProps) {
  return (
    <div role="alert" data-testid="page-failed">
      <h1>This page could not be shown</h1>
      <p>
        {error instanceof Error ? error.message : String(error)}. Nothing was lost: the emergency stop above still stops
        any running session.
      </p>
      <p className="actions">
        <button type="button" onClick={resetErrorBoundary}>
          Try again
        </button>{" "}
        <Link to="/patients">Patients</Link>
      </p>
    </div>
  );
}

function Shell({ children }: { children: ReactNode }) {
  const { user, loading, logout } = useAuth();
  const location = useLocation();
  // the service's facts: the clinic's time zone, every time on every page is shown in it
  const health = useHealth();
  if (health.data) setClinicTimeZone(health.data.clinic_time_zone);
  const viewerUrl = health.data?.viewer_url;
  // once signed in, the live viewer's WebAssembly is made ready in the background (a second
  // after the page settles), so that opening a session's live page shows it at once
  useEffect(() => {
    if (!user) return;
    const timer = setTimeout(() => {
      if (viewerUrl) void prewarmViewer(viewerUrl);
      void queryClient.prefetchQuery(devicesQuery); // the devices' measures and words, for every page
    }, 1000);
    return () => clearTimeout(timer);
  }, [user, viewerUrl]);
  // a new page: the keyboard focus goes to its content (not left on the page's body, where a
  // screen reader says nothing of the new page), unless the page itself put it somewhere
  const first = useRef(true);
  // biome-ignore lint/correctness/useExhaustiveDependencies: on each new page
  useEffect(() => {
    if (first.current) {
      first.current = false;
      return;
    }
    const t = setTimeout(() => {
      const active = document.activeElement;
      if (!active || active === document.body) document.getElementById("main")?.focus({ preventScroll: true });
    }, 0);
    return () => clearTimeout(t);
  }, [location.pathname]);
  if (loading || health.isPending)
    return (
      <p className="page muted" role="status">
        Loading…
      </p>
    );
  if (!user) {
    rememberPage(location.pathname + location.search);
    return <Navigate to="/login" replace />;
  }
  const forced = user.must_change_password;
  if (forced && location.pathname !== "/password") return <Navigate to="/password" replace />;
  return (
    <>
      <a className="skip-link" href="#main">
        Skip to the page's content
      </a>
      <header className="topbar">
        <Link to="/patients" className="brand">
          ReachAssist
        </Link>
        <nav aria-label="Main">
          {forced ? null : <NavLink to="/patients">Patients</NavLink>}
          {user.role === "admin" && !forced ? <NavLink to="/admin/users">Users</NavLink> : null}
          <a href="/docs">API</a>
        </nav>
        <span className="who">
          {user.full_name || user.email} ({user.role === "admin" ? "administrator" : user.role})
        </span>
        {forced ? null : (
          <NavLink to="/password" className="secondary">
            Change password
          </NavLink>
        )}
        <button type="button" className="secondary" onClick={logout}>
          Log out
        </button>
      </header>
      <main className="page" id="main" tabIndex={-1}>
        {/* a page that fails takes only itself down: a new page starts afresh */}
        <ErrorBoundary FallbackComponent={PageFailed} resetKeys={[location.pathname]}>
          {children}
        </ErrorBoundary>
      </main>
    </>
  );
}

export function App() {
  return (
    <AuthProvider>
      {/* once for every signed-in page, above each page's header */}
      <EmergencyBanner />
      <Routes>
        <Route path="/login" element={<LoginPage />} />
        <Route path="/" element={<Navigate to="/patients" replace />} />
        <Route
          path="/patients"
          element={
            <Shell>
              <PatientsPage />
            </Shell>
          }
        />
        <Route
          path="/patients/new"
          element={
            <Shell>
              <PatientFormPage />
            </Shell>
          }
        />
        <Route
          path="/patients/:id"
          element={
            <Shell>
              <PatientPage />
            </Shell>
          }
        />
        <Route
          path="/patients/:id/edit"
          element={
            <Shell>
              <PatientFormPage />
            </Shell>
          }
        />
        <Route
          path="/patients/:id/sessions/new"
          element={
            <Shell>
              <NewSessionPage />
            </Shell>
          }
        />
        <Route
          path="/sessions/:id/live"
          element={
            <Shell>
              <LiveSessionPage />
            </Shell>
          }
        />
        <Route
          path="/sessions/:id"
          element={
            <Shell>
              <ResultsPage />
            </Shell>
          }
        />
        <Route
          path="/password"
          element={
            <Shell>
              <ChangePasswordPage />
            </Shell>
          }
        />
        <Route
          path="/admin/users"
          element={
            <Shell>
              <UsersPage />
            </Shell>
          }
        />
        <Route
          path="*"
          element={
            <Shell>
              <p>
                No such page. <Link to="/patients">Patients</Link>
              </p>
            </Shell>
          }
        />
      </Routes>
    </AuthProvider>
  );
}
