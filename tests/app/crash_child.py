"""Child process of the crash test: runs simulated sessions through the real store until killed.

After every committed answer, takeover and step it prints one line (flushed), so the
parent knows exactly what the store had acknowledged before the SIGKILL:
``STEP <block_id> <env_step> <t_mono>``, ``TAKEOVER <id> <t_mono>``, ``ANSWER <id,id,...> <t_mono>``.
"""

from __future__ import annotations

import sys
import time

from app.core.protocol import PROTOCOL_DIR, load_protocol
from app.core.session import SessionState, StudySession
from app.core.storage import StudyStore
from tests.app.study_helpers import answers_for, step_row


def main(db: str, hz: float) -> None:
    proto = load_protocol(PROTOCOL_DIR / "pilot.toml")
    store = StudyStore(db)
    dt = 1.0 / hz
    n = 0
    while True:
        n += 1
        s = StudySession.new(store, proto, f"P{n:03d}", "crash-test")
        s.give_consent(True, {})
        s.instructions_done()
        k = 0
        while s.state != SessionState.COMPLETED:
            if s.state == SessionState.CLOSING and not s.pending_instruments:
                s.finish()
            elif s.state == SessionState.READY:
                plan = s.start_block()
                for i in range(40):
                    store.add_step(plan.block_id, step_row(i))
                    print(f"STEP {plan.block_id} {i} {time.monotonic():.6f}", flush=True)
                    if i % 10 == 9:
                        t = store.add_takeover_request(plan.block_id, i - 4, 0.9)
                        store.finish_takeover(t, i // 10, i - 4, i, 1, 0.7, 0.5, 0.8)
                        print(f"TAKEOVER {t} {time.monotonic():.6f}", flush=True)
                    time.sleep(dt)
                s.finish_block(40)
            else:
                inst = s.pending_instruments[0]
                before = {a["answer_id"] for a in store.answers(s.session_id)}
                s.submit_questionnaire(inst.id, answers_for(inst, k))
                k += 1
                ids = sorted({a["answer_id"] for a in store.answers(s.session_id)} - before)
                print(f"ANSWER {','.join(map(str, ids))} {time.monotonic():.6f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]))
