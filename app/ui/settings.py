"""Interface-only timings (how long countdowns last, how often the dashboard redraws).

These are presentation choices, not study parameters: anything a study reports (control
rate, T, freezing, when the evaluation is asked) comes from the protocol.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class UiSettings:
    resume_countdown_s: int = 3
    """Seconds counted down before driving resumes after a pause."""
    handback_countdown_s: int = 2
    """Seconds counted down before the agent drives again after a takeover's prompts."""
    countdown_tick_ms: int = 1000
    """Length of one countdown tick (tests and the simulated participant shorten it)."""
    frame_size: tuple[int, int] = (400, 400)
    """Top-down frame size rendered per control step (MetaDrive renders ~17 ms at 400 px)."""
    dashboard_refresh_ms: int = 500
    """How often the operator dashboard redraws its plots."""
    operator_notices_on_participant_screen: bool = False
    """Also show operator notices (a prompt not answered in time, training failed) above the
    participant's screen. Off: they appear only on the operator dashboard, which is shown
    without taking the keyboard focus from the participant's window."""
