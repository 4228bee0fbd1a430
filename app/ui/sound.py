"""The takeover alert sound.

PySide6-Essentials has no QtMultimedia, so the alert plays through pygame's mixer (SDL),
which is a pinned dependency anyway; if no audio device opens, QApplication.beep() is the
fallback. The WAV is generated once into assets/sounds/ (two rising tones, 0.5 s).
"""

from __future__ import annotations

import logging
import wave
from pathlib import Path

import numpy as np
from PySide6.QtWidgets import QApplication

log = logging.getLogger("app.ui.sound")
ASSETS = Path(__file__).resolve().parents[2] / "assets" / "sounds"
ALERT_WAV = ASSETS / "alert.wav"


def write_alert_wav(path: Path = ALERT_WAV, rate: int = 22050) -> Path:
    """Two rising 880/1320 Hz tones with soft edges: audible over engine noise, not shrill."""
    parts = []
    for freq, dur in ((880.0, 0.22), (1320.0, 0.28)):
        t = np.arange(int(rate * dur)) / rate
        env = np.minimum(1.0, np.minimum(t, dur - t) / 0.02)
        parts.append(0.5 * env * np.sin(2 * np.pi * freq * t))
    pcm = (np.concatenate(parts) * 32767).astype("<i2")
    path.parent.mkdir(parents=True, exist_ok=True)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(pcm.tobytes())
    return path


class AlertSound:
    """Plays the alert without blocking (the mixer runs on SDL's audio thread)."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.backend = "none"
        self.plays = 0
        self._sound = None
        if not enabled:
            return
        try:
            import pygame.mixer

            if not ALERT_WAV.exists():
                write_alert_wav()
            pygame.mixer.init()
            self._sound = pygame.mixer.Sound(str(ALERT_WAV))
            self.backend = "pygame"
        except Exception as exc:  # no audio device: a beep is better than silence
            log.info("alert sound falls back to the system beep (%s)", exc)
            self.backend = "beep"

    def play(self) -> None:
        if not self.enabled:
            return
        self.plays += 1
        if self._sound is not None:
            self._sound.play()
        else:
            QApplication.beep()

    def close(self) -> None:
        if self._sound is not None:
            import pygame.mixer

            pygame.mixer.quit()
            self._sound = None
