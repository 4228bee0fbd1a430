"""Each screen's controls work from the keyboard alone; answers are required, never preselected."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt

from app.core.devices.keyboard import KeyboardDevice
from app.core.questionnaires import AGSA_3ITEM, NASA_TLX
from app.ui.keys import key_label
from app.ui.widgets.choice import evaluation_prompt, preference_prompt
from app.ui.widgets.questionnaire import ItemSpec, QuestionnairePage
from app.ui.widgets.sim_view import SimView, ViewState
from app.ui.widgets.text_screen import Action, TextScreen

KEYS = KeyboardDevice().cfg.keys


def key_of(control: str) -> str:
    return key_label(KEYS[control][0])


def test_evaluation_prompt_requires_a_confirmed_answer(qtbot, themed):
    p = evaluation_prompt(key_of)
    qtbot.addWidget(p)
    got = []
    p.sig_answered.connect(lambda v, rt: got.append((v, rt)))
    assert p.selected is None and not p.confirm_button.isEnabled()
    qtbot.keyClick(p, Qt.Key_Return)  # nothing selected: no answer
    assert got == []
    qtbot.keyClick(p, Qt.Key_N)
    assert p.selected == 0
    qtbot.keyClick(p, Qt.Key_Left)  # arrows move the choice
    assert p.selected == 1
    qtbot.wait(20)
    qtbot.keyClick(p, Qt.Key_Return)
    assert len(got) == 1 and got[0][0] == 1 and got[0][1] >= 0.02
    qtbot.keyClick(p, Qt.Key_Return)  # one answer per question
    assert len(got) == 1
    p.start()
    assert p.selected is None and not any(b.isChecked() for b in p.buttons)


def test_preference_prompt_by_device_buttons(qtbot, themed):
    p = preference_prompt(key_of)
    qtbot.addWidget(p)
    got = []
    p.sig_answered.connect(lambda v, rt: got.append(v))
    assert p.press_button("same") and p.selected == 0.5
    assert p.press_button("worse") and p.selected == 0.0
    assert not p.press_button("yes")
    p.press_button("confirm")
    assert got == [0.0]


def test_questionnaire_from_keyboard(qtbot, themed):
    items = [ItemSpec.from_any(i) for i in AGSA_3ITEM.items]
    page = QuestionnairePage(AGSA_3ITEM.title, items)
    qtbot.addWidget(page)
    got = []
    page.sig_submitted.connect(lambda a, m: got.append((a, m)))
    qtbot.keyClick(page, Qt.Key_Return)
    assert got == [] and "3 left" in page.error.text()
    qtbot.keyClick(page, Qt.Key_4)  # digit answers and moves to the next item
    assert page.current == 1
    qtbot.keyClick(page, Qt.Key_Right)  # first arrow press picks the middle
    qtbot.keyClick(page, Qt.Key_Right)
    qtbot.keyClick(page, Qt.Key_Return)
    assert got == [] and page.current == 2  # jumps to the unanswered item
    qtbot.keyClick(page, Qt.Key_1)
    qtbot.keyClick(page, Qt.Key_Return)
    answers, meta = got[0]
    assert answers == {"performance": 4, "anxiety": 4, "devotion": 1}
    assert meta["order"] == ["performance", "anxiety", "devotion"] and set(meta["rt_s"]) == set(answers)


def test_nasa_tlx_21_ticks(qtbot, themed):
    page = QuestionnairePage(NASA_TLX.title, [ItemSpec.from_any(i) for i in NASA_TLX.items])
    qtbot.addWidget(page)
    assert page.bars[0].spec.values == list(range(0, 101, 5))
    qtbot.keyClick(page, Qt.Key_5)  # digits do not apply to a 21-tick scale
    assert page.bars[0].value is None
    qtbot.keyClick(page, Qt.Key_Right)
    qtbot.keyClick(page, Qt.Key_Right)
    assert page.bars[0].value == 55


def test_consent_decline_needs_a_second_press(qtbot, themed):
    s = TextScreen("Consent", "text", [Action("I do not agree", "decline", "D", confirm="Sure?"),
                                        Action("I agree", "agree", "A", primary=True)])
    qtbot.addWidget(s)
    got = []
    s.sig_chosen.connect(got.append)
    qtbot.keyClick(s, Qt.Key_D)
    assert got == [] and not s.notice.isHidden()
    qtbot.keyClick(s, Qt.Key_X)  # any other key disarms
    qtbot.keyClick(s, Qt.Key_D)
    assert got == []
    qtbot.keyClick(s, Qt.Key_D)
    assert got == ["decline"]


def test_consent_agree_with_enter(qtbot, themed):
    s = TextScreen("Consent", "text", [Action("I do not agree", "decline", "D", confirm="Sure?"),
                                        Action("I agree", "agree", "A", primary=True)])
    qtbot.addWidget(s)
    with qtbot.waitSignal(s.sig_chosen) as blocker:
        qtbot.keyClick(s, Qt.Key_Return)
    assert blocker.args == ["agree"]


def test_sim_view_paints_frame_and_overlays(qtbot, themed):
    v = SimView()
    qtbot.addWidget(v)
    v.resize(600, 600)
    frame = np.zeros((400, 400, 3), np.uint8)
    frame[:, :, 1] = 200
    v.show_frame(frame, ViewState(controller="human", speed_kmh=42, tendency=0.8, banner="TAKE OVER"))
    img = v.grab().toImage()
    assert v.frames_painted >= 1
    c = img.pixelColor(300, 150)  # inside the scene, away from overlays: the frame's green
    assert c.green() > 150 and c.red() < 80
