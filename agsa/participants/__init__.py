"""The Participant protocol and simulated participants built on MetaDrive's PPO expert."""

from agsa.participants.base import DriveContext, Participant, Segment
from agsa.participants.simulated import (
    Profile,
    SimulatedParticipant,
    load_profile,
    load_profiles,
    make_participant,
)

__all__ = [
    "DriveContext",
    "Participant",
    "Profile",
    "Segment",
    "SimulatedParticipant",
    "load_profile",
    "load_profiles",
    "make_participant",
]
