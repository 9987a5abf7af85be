"""The user administration in the browser (issue 16, point 7), against the real server: an
admin adds a therapist, who must choose their own password at the first log-in; deactivates and
reactivates them; resets a password; hands patients over; cannot lock themselves out."""

from __future__ import annotations

import re

import httpx
from playwright.sync_api import Locator, Page, expect

from tests.e2e.conftest import DEMO_EMAIL, DEMO_PASSWORD, login, shot
from tests.e2e.test_dashboard import no_horizontal_overflow
from tests.serving import Server

ADMIN = "demo.admin@reachassist.example"
TEMP, OWN = "first-pass-42", "nias-own-pass-7"


def _logout(page: Page) -> None:
    page.get_by_role("button", name="Log out").click()
    expect(page).to_have_url(re.compile(r"/login"))


def _row(page: Page, email: str) -> Locator:
    return page.get_by_test_id(f"user-{email}")


def test_an_admin_manages_users_and_a_new_therapist_chooses_a_password(
    page: Page, server: Server
) -> None:
    login(page, ADMIN, DEMO_PASSWORD)
    page.get_by_role("link", name="Users").click()
    expect(page.get_by_role("heading", name="Users", exact=True)).to_be_visible()
    me = _row(page, ADMIN)
    expect(me).to_contain_text("(you)")
    # one's own account: no deactivate, no reset, no role change here
    expect(me.get_by_role("button", name="Deactivate")).to_have_count(0)
    expect(me.get_by_role("combobox")).to_have_count(0)
    expect(_row(page, DEMO_EMAIL)).to_contain_text("23")  # the demo therapist's patients

    form = page.get_by_role("form", name="Add a user")
    form.get_by_label("Name").fill("Nia New")
    form.get_by_label("E-mail").fill("nia@clinic.example")
    form.get_by_label("Temporary password").fill("short")
    form.get_by_role("button", name="Add user").click()
    expect(page.get_by_test_id("add-user-error")).to_contain_text("at least 10 characters")
    form.get_by_label("Temporary password").fill(TEMP)
    form.get_by_role("button", name="Add user").click()
    expect(page.get_by_test_id("add-user-done")).to_contain_text("Nia New (nia@clinic.example)")
    expect(_row(page, "nia@clinic.example")).to_contain_text("must choose a password")
    # the same address again: the server's refusal, in words
    form.get_by_label("Name").fill("Nia Again")
    form.get_by_label("E-mail").fill("nia@clinic.example")
    form.get_by_label("Temporary password").fill(TEMP)
    form.get_by_role("button", name="Add user").click()
    expect(page.get_by_test_id("add-user-error")).to_contain_text("exists already")
    for w, h in ((1280, 800), (1024, 768)):
        page.set_viewport_size({"width": w, "height": h})
        no_horizontal_overflow(page)
        shot(page, f"{w}x{h}-admin-users")
    page.set_viewport_size({"width": 1280, "height": 800})
    _logout(page)

    # the new therapist: the password page first, nothing else until it is done
    page.goto("/login")
    page.get_by_label("E-mail").fill("nia@clinic.example")
    page.get_by_label("Password").fill(TEMP)
    page.get_by_role("button", name="Log in").click()
    expect(page).to_have_url(re.compile(r"/password$"))
    expect(page.get_by_test_id("must-change")).to_be_visible()
    shot(page, "1280x800-password-first-login")
    page.goto("/patients")
    expect(page).to_have_url(re.compile(r"/password$"))
    page.get_by_label("Password you were given").fill("not-the-one-1")
    page.get_by_label("New password", exact=True).fill(OWN)
    page.get_by_label("New password again").fill(OWN)
    page.get_by_role("button", name="Save the new password").click()
    expect(page.get_by_test_id("password-error")).to_contain_text("not right")
    page.get_by_label("Password you were given").fill(TEMP)
    page.get_by_label("New password again").fill(OWN + "x")
    page.get_by_role("button", name="Save the new password").click()
    expect(page.get_by_test_id("password-error")).to_contain_text("differ")
    page.get_by_label("New password again").fill(OWN)
    page.get_by_role("button", name="Save the new password").click()
    expect(page.get_by_role("heading", name="Patients")).to_be_visible()
    expect(page.get_by_role("link", name="Users")).to_have_count(0)  # a therapist: no admin page
    page.goto("/admin/users")
    expect(page.get_by_role("alert")).to_contain_text("Only an administrator")
    _logout(page)

    # the admin hands the demo therapist's patients to Nia and back, deactivates and
    # reactivates her, and resets her password
    login(page, ADMIN, DEMO_PASSWORD)
    page.goto("/admin/users")
    demo = _row(page, DEMO_EMAIL)
    demo.get_by_role("button", name="Hand over patients").click()
    demo.get_by_label("To").select_option(label="Nia New (Therapist)")
    demo.get_by_role("button", name="Hand over 23").click()
    expect(demo).to_contain_text("23 patients handed to Nia New")
    nia = _row(page, "nia@clinic.example")
    expect(nia.locator("td").nth(4)).to_have_text("23")
    nia.get_by_role("button", name="Hand over patients").click()
    nia.get_by_label("To").select_option(label="Demo Therapist (Therapist)")
    nia.get_by_role("button", name="Hand over 23").click()
    expect(nia).to_contain_text("handed to Demo Therapist")

    nia.get_by_role("button", name="Deactivate").click()
    expect(nia).to_contain_text("Deactivated")
    expect(nia.get_by_role("button", name="Reactivate")).to_be_visible()
    token_url = f"{server.base}/api/v1/auth/token"
    nia_form = {"username": "nia@clinic.example", "password": OWN}
    assert httpx.post(token_url, data=nia_form).status_code == 401
    nia.get_by_role("button", name="Reactivate").click()
    expect(nia).to_contain_text("Active")
    assert httpx.post(token_url, data=nia_form).status_code == 200

    nia.get_by_role("button", name="Reset password").click()
    nia.get_by_label("Temporary password").fill("reset-pass-99")
    nia.get_by_role("button", name="Set temporary password").click()
    expect(nia).to_contain_text("must choose a password")
    # the role: made an admin from the list
    nia.get_by_label("Role of Nia New").select_option("admin")
    expect(nia).to_contain_text("Role changed")
