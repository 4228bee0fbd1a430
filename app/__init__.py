"""The study application: Qt-free core (app/core) and the PySide6 interface (app/ui)."""
