// The administration of users (admins only): add a therapist or admin, rename, change the role,
// deactivate and reactivate, reset a password (the user chooses their own at the next log-in),
// and hand a user's patients to another. Each change is audited by the server.
import { useMutation, useQuery, useQueryClient } from "@tanstack/react-query";
import { type FormEvent, useState } from "react";
import { api, errorMessage, type Schemas } from "../api/client";
import { useAuth } from "../auth";
import { ApiError, keys } from "../lib/queries";
import { passwordProblem } from "./ChangePassword";

type AdminUser = Schemas["UserAdminPublic"];
type Role = AdminUser["role"];
const ROLE_WORDS: Record<Role, string> = { therapist: "Therapist", admin: "Administrator" };
const ROLES = Object.keys(ROLE_WORDS);
const isRole = (v: string): v is Role => ROLES.includes(v);

function useUsers() {
  return useQuery<AdminUser[], ApiError>({
    queryKey: keys.users,
    queryFn: async () => {
      const r = await api.GET("/api/v1/users");
      if (!r.data) throw new ApiError(errorMessage(r.error, "The users could not be loaded"));
      return r.data;
    },
  });
}

/** One change to one user; the list is read again after it. */
function useUserChange() {
  const qc = useQueryClient();
  return useMutation<AdminUser, ApiError, { id: number; body: Schemas["UserUpdate"] }>({
    mutationFn: async ({ id, body }) => {
      const r = await api.PATCH("/api/v1/users/{user_id}", { params: { path: { user_id: id } }, body });
      if (!r.data) throw new ApiError(errorMessage(r.error, "The change was not saved"));
      return r.data;
    },
    onSettled: () => qc.invalidateQueries({ queryKey: keys.users }),
  });
}

function AddUser() {
  const qc = useQueryClient();
  const [form, setForm] = useState<Schemas["UserCreate"]>({
    full_name: "",
    email: "",
    role: "therapist",
    password: "",
  });
  const [error, setError] = useState<string | null>(null);
  const [done, setDone] = useState<string | null>(null);
  const add = useMutation<AdminUser, ApiError, Schemas["UserCreate"]>({
    mutationFn: async (body) => {
      const r = await api.POST("/api/v1/users", { body });
      if (!r.data) throw new ApiError(errorMessage(r.error, "The user was not added"));
      return r.data;
    },
    onSuccess: (u) => {
      setDone(
        `${u.full_name} (${u.email}) was added. Give them the temporary password: they choose their own at their first log-in.`,
      );
      setForm({ full_name: "", email: "", role: "therapist", password: "" });
      void qc.invalidateQueries({ queryKey: keys.users });
    },
    onError: (e) => setError(e.message),
  });

  function submit(e: FormEvent) {
    e.preventDefault();
    setDone(null);
    const problem = !form.full_name.trim()
      ? "Enter the person's name."
      : !/^[^@\s]+@[^@\s]+$/.test(form.email.trim())
        ? "Enter an e-mail address such as name@clinic.org."
        : (passwordProblem(form.password)?.replace("The new password", "The temporary password") ?? null);
    setError(problem);
    if (!problem) add.mutate({ ...form, full_name: form.full_name.trim(), email: form.email.trim() });
  }

  return (
    <form onSubmit={submit} noValidate aria-label="Add a user" className="add-user">
      <label>
        Name{" "}
        <input
          value={form.full_name}
          onChange={(e) => setForm({ ...form, full_name: e.target.value })}
          autoComplete="off"
        />
      </label>
      <label>
        E-mail{" "}
        <input
          type="email"
          value={form.email}
          onChange={(e) => setForm({ ...form, email: e.target.value })}
          autoComplete="off"
        />
      </label>
      <label>
        Role
        <select
          value={form.role}
          onChange={(e) => {
            const r = e.target.value;
            if (isRole(r)) setForm({ ...form, role: r });
          }}
        >
          <option value="therapist">{ROLE_WORDS.therapist}</option>
          <option value="admin">{ROLE_WORDS.admin}</option>
        </select>
      </label>
      <label>
        Temporary password{" "}
        <input
          type="password"
          value={form.password}
          onChange={(e) => setForm({ ...form, password: e.target.value })}
          autoComplete="new-password"
        />
      </label>
      <button type="submit" disabled={add.isPending}>
        {add.isPending ? "Adding…" : "Add user"}
      </button>
      {error ? (
        <p className="error" role="alert" data-testid="add-user-error">
          {error}
        </p>
      ) : null}
      {done ? (
        <p className="notice" role="status" data-testid="add-user-done">
          {done}
        </p>
      ) : null}
    </form>
  );
}

type Mode = "rename" | "reset" | "handover" | null;

function UserRow({ u, users, me }: { u: AdminUser; users: AdminUser[]; me: number }) {
  const change = useUserChange();
  const qc = useQueryClient();
  const [mode, setMode] = useState<Mode>(null);
  const [text, setText] = useState("");
  const [to, setTo] = useState("");
  const [error, setError] = useState<string | null>(null);
  const [done, setDone] = useState<string | null>(null);
  const self = u.id === me;
  const handover = useMutation<Schemas["PatientsReassigned"], ApiError, number>({
    mutationFn: async (toId) => {
      const r = await api.POST("/api/v1/users/{user_id}/patients/reassign", {
        params: { path: { user_id: u.id } },
        body: { to_user_id: toId },
      });
      if (!r.data) throw new ApiError(errorMessage(r.error, "The patients were not handed over"));
      return r.data;
    },
    onSettled: () => qc.invalidateQueries({ queryKey: keys.users }),
  });

  function run(body: Schemas["UserUpdate"], said: string) {
    setError(null);
    setDone(null);
    change.mutate(
      { id: u.id, body },
      {
        onSuccess: () => {
          setDone(said);
          setMode(null);
          setText("");
        },
        onError: (e) => setError(e.message),
      },
    );
  }

  function submit(e: FormEvent) {
    e.preventDefault();
    if (mode === "rename") {
      if (!text.trim()) return setError("Enter the name.");
      run({ full_name: text.trim() }, "Name saved.");
    } else if (mode === "reset") {
      const problem = passwordProblem(text);
      if (problem) return setError(problem.replace("The new password", "The temporary password"));
      run({ password: text }, "Password reset: they choose their own at their next log-in.");
    } else if (mode === "handover") {
      const target = users.find((x) => String(x.id) === to);
      if (!target) return setError("Choose who takes the patients over.");
      setError(null);
      handover.mutate(target.id, {
        onSuccess: (r) => {
          setDone(`${r.moved} patient${r.moved === 1 ? "" : "s"} handed to ${target.full_name}.`);
          setMode(null);
        },
        onError: (e2) => setError(e2.message),
      });
    }
  }

  const others = users.filter((x) => x.id !== u.id && x.is_active);
  const status = !u.is_active ? "Deactivated" : u.must_change_password ? "Active (must choose a password)" : "Active";
  return (
    <tr className={u.is_active ? "" : "inactive"} data-testid={`user-${u.email}`}>
      <td>
        {u.full_name}
        {self ? " (you)" : ""}
      </td>
      <td>{u.email}</td>
      <td>
        {self ? (
          ROLE_WORDS[u.role]
        ) : (
          <select
            aria-label={`Role of ${u.full_name}`}
            value={u.role}
            disabled={change.isPending}
            onChange={(e) => {
              const r = e.target.value;
              if (isRole(r)) run({ role: r }, "Role changed: they log in again.");
            }}
          >
            <option value="therapist">{ROLE_WORDS.therapist}</option>
            <option value="admin">{ROLE_WORDS.admin}</option>
          </select>
        )}
      </td>
      <td>{status}</td>
      <td>{u.patients}</td>
      <td>
        <div className="actions">
          <button
            type="button"
            className="link"
            onClick={() => {
              setMode("rename");
              setText(u.full_name);
              setError(null);
            }}
          >
            Rename
          </button>
          {self ? null : u.is_active ? (
            <button
              type="button"
              className="link"
              onClick={() => run({ is_active: false }, "Deactivated: they are logged out and cannot log in.")}
            >
              Deactivate
            </button>
          ) : (
            <button type="button" className="link" onClick={() => run({ is_active: true }, "Reactivated.")}>
              Reactivate
            </button>
          )}
          {self ? null : (
            <button
              type="button"
              className="link"
              onClick={() => {
                setMode("reset");
                setText("");
                setError(null);
              }}
            >
              Reset password
            </button>
          )}
          {u.patients > 0 ? (
            <button
              type="button"
              className="link"
              onClick={() => {
                setMode("handover");
                setError(null);
              }}
            >
              Hand over patients
            </button>
          ) : null}
        </div>
        {mode ? (
          <form
            onSubmit={submit}
            aria-label={`${mode === "rename" ? "Rename" : mode === "reset" ? "Reset the password of" : "Hand over the patients of"} ${u.full_name}`}
          >
            {mode === "handover" ? (
              <label>
                To{" "}
                <select value={to} onChange={(e) => setTo(e.target.value)}>
                  <option value="">Choose…</option>
                  {others.map((x) => (
                    <option key={x.id} value={x.id}>
                      {x.full_name} ({ROLE_WORDS[x.role]})
                    </option>
                  ))}
                </select>
              </label>
            ) : (
              <label>
                {mode === "rename" ? "Name" : "Temporary password"}
                <input
                  type={mode === "reset" ? "password" : "text"}
                  value={text}
                  onChange={(e) => setText(e.target.value)}
                  autoComplete={mode === "reset" ? "new-password" : "off"}
                  autoFocus
                />
              </label>
            )}
            <button type="submit">
              {mode === "rename" ? "Save" : mode === "reset" ? "Set temporary password" : `Hand over ${u.patients}`}
            </button>
            <button type="button" className="secondary" onClick={() => setMode(null)}>
              Cancel
            </button>
          </form>
        ) : null}
        {error ? (
          <p className="error" role="alert">
            {error}
          </p>
        ) : null}
        {done ? (
          <p className="muted" role="status">
            {done}
          </p>
        ) : null}
      </td>
    </tr>
  );
}

export function UsersPage() {
  const { user } = useAuth();
  const users = useUsers();
  if (user?.role !== "admin") return <p role="alert">Only an administrator manages users.</p>;
  return (
    <section aria-labelledby="users-title">
      <h1 id="users-title">Users</h1>
      <details className="help">
        <summary>What happens when…</summary>
        <ul>
          <li>
            A new user or a reset password gets a temporary password: the person chooses their own at their next log-in.
          </li>
          <li>
            Deactivating logs the person out at once and stops them logging in; their patients stay theirs until handed
            over. Reactivate to undo.
          </li>
          <li>
            The last active administrator cannot be deactivated or made a therapist. You change your own password under
            “Change password”.
          </li>
        </ul>
      </details>
      <h2>Add a user</h2>
      <AddUser />
      <h2>All users</h2>
      {users.isPending ? (
        <p role="status">Loading…</p>
      ) : users.isError ? (
        <p className="error" role="alert">
          {users.error.message}
        </p>
      ) : (
        <table className="users">
          <thead>
            <tr>
              <th>Name</th>
              <th>E-mail</th>
              <th>Role</th>
              <th>Status</th>
              <th>Patients</th>
              <th>Actions</th>
            </tr>
          </thead>
          <tbody>
            {users.data.map((u) => (
              <UserRow key={u.id} u={u} users={users.data} me={user.id} />
            ))}
          </tbody>
        </table>
      )}
    </section>
  );
}
