"""The columns of every exported TSV, with the descriptions that go into the JSON sidecars.

One place says what each column means, its unit and its levels; the export writes
exactly these columns in this order, and a test checks that every column of every
file has a sidecar entry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ColumnSpec:
    name: str
    description: str
    units: str | None = None
    levels: dict[str, str] | None = None

    def sidecar(self) -> dict[str, Any]:
        out: dict[str, Any] = {"Description": self.description}
        if self.units:
            out["Units"] = self.units
        if self.levels:
            out["Levels"] = self.levels
        return out


C = ColumnSpec
_BLOCK_ID = [
    C("block_id", "Database id of the block attempt (unique in the export)."),
    C("block_index", "Position of the block in the session: 0 = practice, 1..n = condition blocks in order."),
    C("attempt", "Attempt number of the block: > 1 when it was restarted after an interruption."),
    C("condition", "Condition (algorithm) name from the protocol."),
    C("kind", "Block kind.", levels={"practice": "practice block (not part of the results)",
                                     "condition": "a condition block"}),
]
_CONTROLLER = {"agent": "the learning agent drove", "human": "the participant drove",
               "alert": "the car coasted while a slowed alert waited for the participant (trains nothing)"}

COLUMNS: dict[str, list[ColumnSpec]] = {
    "participants": [
        C("participant_id", "Pseudonymous participant label (sub-<ID>); never a name."),
        C("number", "Participant number; it determines the counterbalanced condition order."),
        C("protocol_name", "Study protocol the participant was registered under."),
        C("condition_order", "Comma-separated condition order assigned from the participant number."),
        C("created_utc", "When the participant was registered (ISO-8601 UTC)."),
        C("status", "Participant status.", levels={"active": "registered, data present"}),
        C("n_sessions", "Number of sessions recorded."),
        C("sessions_completed", "Number of sessions that reached the end."),
    ],
    "phenotype": [
        C("participant_id", "Participant label (sub-<ID>)."),
        C("session", "Session number."),
        C("block_index", "Block after which the questionnaire was given (n/a: end of session)."),
        C("condition", "Condition of that block (n/a: end of session)."),
        C("timing", "When the instrument was given.", levels={"after-block": "after a condition block",
                                                              "after-session": "at the end of the session"}),
        C("instrument_id", "Instrument identifier."),
        C("instrument_version", "Version of the instrument's wording and scale."),
        C("item_id", "Item identifier."),
        C("item_text", "The item exactly as shown."),
        C("value", "The answer: the selected tick of the item's scale."),
        C("anchor_low", "Label shown at the low end of the scale."),
        C("anchor_high", "Label shown at the high end of the scale."),
        C("presented_position", "0-based position at which the item was shown."),
        C("response_time_s", "Time from showing the item to the answer.", "s"),
        C("answered_utc", "When the page of answers was committed (ISO-8601 UTC)."),
    ],
    "blocks": [
        *_BLOCK_ID,
        C("resumed_from_block", "block_id of the interrupted attempt this attempt restarted (n/a: first attempt)."),
        C("resumed_from_checkpoint", "Checkpoint the restarted attempt loaded (n/a: from scratch)."),
        C("start_env_step", "Environment step count the attempt started from (the checkpoint's)."),
        C("env_steps_budget", "Environment-step budget of the block from the protocol."),
        C("env_steps_done", "Environment steps completed when the block ended (n/a: did not end)."),
        C("status", "How the attempt ended.", levels={
            "completed": "budget reached", "interrupted": "the app stopped (crash, kill) during the block",
            "aborted": "the session was stopped during the block", "running": "still running at export"}),
        C("started_utc", "Block start (ISO-8601 UTC)."),
        C("ended_utc", "Block end (ISO-8601 UTC)."),
        C("anchor_utc", "UTC (Unix seconds) at the block's clock anchor.", "s"),
        C("anchor_mono", "Monotonic clock reading at the anchor; onset_s = t_mono - anchor_mono.", "s"),
    ],
    "steps": [
        *_BLOCK_ID,
        C("env_step", "Environment step index (counts across episodes of the block's agent)."),
        C("episode", "Episode index within the block."),
        C("map_seed", "MetaDrive map seed of the episode."),
        C("onset_s", "Time of the step since the block's anchor (one monotonic clock).", "s"),
        C("t_utc", "Time of the step (ISO-8601 UTC, from the block's anchor)."),
        C("controller", "Who was in control at this step.", levels=_CONTROLLER),
        C("agent_steer", "The learning agent's proposed steering, [-1, 1], positive = left."),
        C("agent_throttle", "The learning agent's proposed throttle, [-1, 1], negative = brake."),
        C("exec_steer", "Steering actually executed (the participant's when controller = human)."),
        C("exec_throttle", "Throttle actually executed."),
        C("gate_tendency", "Gating tendency at this state (value gate: sigmoid(Q_g(s,1) - Q_g(s,0)))."),
        C("gate_q0", "Q_g(s, 0): value of letting the agent continue."),
        C("gate_q1", "Q_g(s, 1): value of asking the participant to take over."),
        C("cost", "Safety cost of the step (1 = crash or out of road)."),
        C("reward", "MetaDrive's environment reward (recorded only; never used for training)."),
        C("success", "1 if the vehicle reached its destination at this step."),
        C("route_completion", "Fraction of the route completed."),
        C("done", "1 if the episode ended at this step."),
        C("latency_ms", "Injected control latency: the delay drawn for the participant's input applied at this"
          " step (remote-operation effect; 0 before any input was due; n/a: no latency injection, e.g. a"
          " headless run).", "ms"),
        C("input_age_ms", "Age of the applied input at this step: step time minus the time the input was read"
          " from the device (the latency plus the wait for the control step; n/a: no latency injection).", "ms"),
        C("speedup", "Simulation speed-up factor in force (simulated time per wall-clock time; n/a: no"
          " latency injection)."),
        C("pos_x", "Ego car's position after the step: x in MetaDrive's world frame (the map's frame, same for"
          " every episode on a map seed; n/a: recorded before poses were, or the env reports none).", "m"),
        C("pos_y", "Ego car's position after the step: y in MetaDrive's world frame (see pos_x).", "m"),
        C("heading", "Ego car's heading after the step, counter-clockwise from the world x axis"
          " (MetaDrive heading_theta; n/a as pos_x).", "rad"),
        C("speed", "Ego car's speed after the step (n/a as pos_x).", "m/s"),
    ],
    "takeovers": [
        *_BLOCK_ID,
        C("takeover_id", "Database id of the takeover."),
        C("segment_index", "Index of the participant's segment in the block's run."),
        C("requested_step", "env_step at which the takeover was requested (the gate said 1)."),
        C("tendency", "Gating tendency when the takeover was requested."),
        C("alert_onset_s", "When the alert was shown, since the block's anchor.", "s"),
        C("alert_utc", "When the alert was shown (ISO-8601 UTC)."),
        C("start_step", "First env_step the participant drove."),
        C("end_step", "env_step after the segment's last step (exclusive)."),
        C("evaluation", "Evaluative feedback I(s_t): was the takeover needed?", levels={"1": "yes", "0": "no"}),
        C("evaluation_rt_s", "Response time of the evaluative answer.", "s"),
        C("evaluation_truth", "Simulated participants only (n/a for people): the ground truth of I(s_t) before "
          "the profile's errors; never trained on.", levels={"1": "needed", "0": "not needed"}),
        C("truth_reasons", "Simulated participants only: which rules of the danger judge fired at s_t, "
          "'+'-joined (in_trouble, leaving_road, collision, wrong_way, stuck; egpo for the EGPO rule)."),
        C("preference", "Preference p_t of this segment over the previous one (n/a for the first).",
          levels={"1.0": "better", "0.5": "about the same", "0.0": "worse"}),
        C("preference_rt_s", "Response time of the preference answer.", "s"),
        C("finished_onset_s", "When the segment's answers were committed, since the block's anchor.", "s"),
        C("status", "Takeover status.", levels={"finished": "segment driven and answered",
                                                "withdrawn": "episode ended during a slowed alert, no segment",
                                                "requested": "alert shown, segment not finished (session killed)"}),
    ],
    "feedback": [
        *_BLOCK_ID,
        C("takeover_id", "The takeover the answer belongs to."),
        C("segment_index", "Index of the segment."),
        C("question", "Which question.", levels={"evaluation": "was the takeover needed (I)",
                                                 "preference": "better than the previous segment (p)"}),
        C("value", "The answer (evaluation: 0/1; preference: 0, 0.5, 1)."),
        C("response_time_s", "Response time.", "s"),
        C("onset_s", "When the answers were committed, since the block's anchor.", "s"),
    ],
    "episodes": [
        *_BLOCK_ID,
        C("episode", "Episode index within the block."),
        C("map_seed", "MetaDrive map seed."),
        C("return", "Episodic environment return."),
        C("cost", "Episodic safety cost."),
        C("success", "1 if the destination was reached."),
        C("route_completion", "Route completion at the end of the episode."),
        C("length", "Episode length in control steps."),
        C("ended_in_takeover", "1 if the episode ended while the participant was in control."),
        C("end_env_step", "env_step of the episode's last step."),
        C("onset_s", "When the episode ended, since the block's anchor.", "s"),
    ],
    "evaluations": [
        *_BLOCK_ID,
        C("evaluation_id", "Database id of the evaluation."),
        C("checkpoint_id", "Checkpoint evaluated (n/a: the final in-memory agent)."),
        C("split", "Map split.", levels={"test": "held-out test maps", "train": "training maps"}),
        C("episodes", "Number of evaluation episodes."),
        C("return_mean", "Mean episodic return of the learning agent alone (Table 4)."),
        C("return_std", "Sample standard deviation (ddof = 1) of the episodic return over the test episodes; empty for one episode."),
        C("cost_mean", "Mean episodic safety cost (Table 4)."),
        C("cost_std", "Sample standard deviation (ddof = 1) of the episodic safety cost over the test episodes; empty for one."),
        C("success_rate", "Fraction of episodes that reached the destination (Table 4)."),
        C("route_completion_mean", "Mean route completion."),
        C("created_utc", "When the evaluation was recorded (ISO-8601 UTC)."),
    ],
    "pauses": [
        C("pause_id", "Database id of the pause."),
        C("block_id", "Block paused (n/a: paused between blocks)."),
        C("condition", "Condition of that block."),
        C("reason", "Reason given."),
        C("started_utc", "Pause start (ISO-8601 UTC)."),
        C("duration_s", "Pause length (n/a: not resumed).", "s"),
    ],
    "devices": [
        C("t_utc", "Time of the event (ISO-8601 UTC)."),
        C("t_mono", "Monotonic clock reading of the recording process.", "s"),
        C("device", "Input device."),
        C("kind", "Event kind (connected, disconnected, calibrated, warning, ...)."),
        C("detail", "Event details as JSON."),
    ],
    "events": [
        C("t_utc", "Time of the event (ISO-8601 UTC)."),
        C("author", "Who recorded it (app = the application itself)."),
        C("text", "What happened (e.g. the session was resumed and from which checkpoint)."),
    ],
}
