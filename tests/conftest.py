"""Shared test set-up: the repository root and the shared material beside it."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

# How the suite shares out over xdist's workers: groups for the shared fixtures, the longest first.
from scheduling import (pytest_collection_modifyitems, pytest_configure, pytest_configure_node,  # noqa: F401
                        pytest_runtest_logreport, pytest_sessionfinish)

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"shared material not found at {SHARED} (it sits beside the repository)")
    return SHARED


CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def chromium():
    """Debian's headless Chromium, driven by Playwright (no browser download): one launch for a
    module's tests, each of which gets its own context (browser_page)."""
    if shutil.which("chromium") is None:
        pytest.skip("Debian's chromium is not installed (tools/setup.sh test installs it as root)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture
def browser_page(chromium):
    """A page in a fresh browser context (its own cookies, storage and cache) of the module's Chromium."""
    context = chromium.new_context()
    try:
        yield context.new_page()
    finally:
        context.close()


# Progress bars stay quiet in tests whatever the terminal.
os.environ.setdefault("CI", "true")
