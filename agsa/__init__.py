"""AGSA: Agent-Gated Shared Autonomy, algorithm and simulation core (no Qt, no database)."""
