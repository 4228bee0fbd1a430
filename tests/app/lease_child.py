"""Child process of the lease tests: starts a session on the pilot protocol and keeps running it.

Prints ``READY <session_id> <block_id>`` once the first block is running, then writes a step
every 50 ms until it is killed (or stopped), as a live session process would.
"""

from __future__ import annotations

import sys
import time

from app.core.protocol import PROTOCOL_DIR, load_protocol
from app.core.session import StudySession
from app.core.storage import StudyStore
from tests.app.study_helpers import step_row


def main(db: str) -> None:
    store = StudyStore(db)
    s = StudySession.new(store, load_protocol(PROTOCOL_DIR / "pilot.toml"), "P001", "lease-test")
    s.give_consent(True, {})
    s.instructions_done()
    plan = s.start_block()
    print(f"READY {s.session_id} {plan.block_id}", flush=True)
    i = 0
    while True:
        store.add_step(plan.block_id, step_row(i))
        i += 1
        time.sleep(0.05)


if __name__ == "__main__":
    main(sys.argv[1])
