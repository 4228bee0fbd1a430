"""The real app on a real X server: Xvfb from Debian, started here.

``main.py app`` runs as a subprocess with ``DISPLAY`` pointing at the Xvfb server and no
``QT_QPA_PLATFORM``, i.e. on Qt's xcb plugin, exactly as ``make run`` starts it on a desktop.
xdotool finds the mapped window and types a real key through the X server (XTEST); the key
(Alt+S, "Start session") must register the suggested participant in the real database file.
"""

from __future__ import annotations

import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _tools() -> tuple[str | None, str | None]:
    return shutil.which("Xvfb"), shutil.which("xdotool")


@pytest.fixture(scope="module")
def xvfb():
    xvfb_bin, xdotool = _tools()
    if not (xvfb_bin and xdotool):
        # A fresh machine: install them the way `make test` does (Debian only, root or sudo).
        subprocess.run(["bash", str(ROOT / "scripts" / "sysdeps.sh"), "--test"], capture_output=True, timeout=600)
        xvfb_bin, xdotool = _tools()
    if not (xvfb_bin and xdotool):
        pytest.skip("Xvfb and xdotool are not installed and could not be installed "
                    "(scripts/sysdeps.sh --test needs Debian's apt-get and root)")
    read_fd, write_fd = os.pipe()
    proc = subprocess.Popen([xvfb_bin, "-displayfd", str(write_fd), "-screen", "0", "1400x900x24", "-nolisten", "tcp"],
                            pass_fds=(write_fd,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write_fd)
    with os.fdopen(read_fd) as fh:
        number = fh.readline().strip()
    if not number:
        proc.kill()
        pytest.fail("Xvfb did not report a display number")
    yield f":{number}"
    proc.terminate()
    proc.wait(timeout=10)


def _env(display: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("QT_QPA_PLATFORM", "WAYLAND_DISPLAY")}
    env.update(DISPLAY=display, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    return env


def _xdotool(display: str, *args: str, timeout: float = 60) -> str:
    out = subprocess.run(["xdotool", *args], env=_env(display), capture_output=True, text=True, timeout=timeout)
    return out.stdout.strip()


@pytest.mark.slow
def test_app_start_screen_on_xvfb_answers_a_key(xvfb, tmp_path):
    db = tmp_path / "study.sqlite"
    app = subprocess.Popen([sys.executable, "main.py", "app", "--db", str(db)], cwd=ROOT, env=_env(xvfb),
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # --sync waits until a window of that name is mapped (the start screen is up).
        wid = _xdotool(xvfb, "search", "--sync", "--onlyvisible", "--name", "^AGSA Study$", timeout=120)
        assert wid, "no visible 'AGSA Study' window on the X server"
        wid = wid.splitlines()[0]
        assert app.poll() is None, app.stdout.read() if app.stdout else ""
        geometry = _xdotool(xvfb, "getwindowgeometry", wid)
        assert "Geometry:" in geometry
        # No window manager on Xvfb: give the window the input focus, then type through XTEST.
        _xdotool(xvfb, "windowfocus", "--sync", wid)
        if os.environ.get("AGSA_SCREENSHOT"):  # look at the real window once (kept out of the repo)
            subprocess.run(["import", "-window", "root", os.environ["AGSA_SCREENSHOT"]], env=_env(xvfb), timeout=60)
        _xdotool(xvfb, "key", "--clearmodifiers", "alt+s")
        deadline = time.monotonic() + 60
        rows: list[tuple] = []
        while time.monotonic() < deadline and not rows:
            time.sleep(0.5)
            if db.exists():
                with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
                    try:
                        rows = con.execute("SELECT participant_id FROM participants").fetchall()
                    except sqlite3.OperationalError:
                        rows = []
        assert rows == [("P001",)], "Alt+S on the start screen did not start a session for P001"
        assert app.poll() is None, "the app exited after the key"
    finally:
        if app.poll() is None:
            app.send_signal(signal.SIGTERM)
            try:
                app.wait(timeout=20)
            except subprocess.TimeoutExpired:
                app.kill()
                app.wait()


def test_no_display_is_one_line_not_an_abort(tmp_path):
    """Qt aborts (SIGABRT) when its xcb plugin cannot connect; the app says why in one line, exit 2."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["QT_QPA_PLATFORM"] = "xcb"
    proc = subprocess.run([sys.executable, "main.py", "app", "--db", str(tmp_path / "s.sqlite")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "DISPLAY" in lines[0], proc.stderr
    assert "--offscreen" in lines[0]
    assert not (tmp_path / "s.sqlite").exists()


def test_plugin_libraries_and_their_debian_packages():
    from app.ui.qt_platform import debian_package, missing_libraries, plugin_path

    assert plugin_path("xcb") is not None and plugin_path("offscreen") is not None
    assert missing_libraries("offscreen") == []  # the platform every other test runs on
    assert debian_package("libxcb-icccm.so.4") == "libxcb-icccm4"
    assert debian_package("libxcb-render-util.so.0") == "libxcb-render-util0"
    assert debian_package("libxkbcommon-x11.so.0") == "libxkbcommon-x11-0"
    assert debian_package("libX11-xcb.so.1") == "libx11-xcb1"
    assert debian_package("libdbus-1.so.3") == "libdbus-1-3"
    assert debian_package("libglib-2.0.so.0") == "libglib2.0-0"
