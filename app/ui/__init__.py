"""PySide6 interface: a thin layer over app.core and agsa."""
