"""Qt-free study layer: protocols, session state machine, storage, export, devices."""
