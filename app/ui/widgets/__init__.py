"""Reusable PySide6 widgets: prompts, questionnaires, text screens, the simulation view."""
