"""`fpte view decision FILE`: one saved decision in the browser.

Per strategy: the K targets as ghosted hands, the terminal hands coloured by evaluator score,
markers at the trajectories' ends (reached / stopped short / in collision), and the chosen
trajectory on the robot with a time slider; FPTE's and the traditional pipeline's choices side
by side in one table and, tinted, in one scene.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fpte.pipeline.decision_file import DecisionFile, StrategyRecord
from fpte.robot.robot_model import RobotModel
from fpte.viewer import colors
from fpte.viewer.drawing import RobotNode, draw_hands, draw_markers, draw_scene
from fpte.viewer.robot_geometry import RobotGeometry


@dataclass
class DecisionView:
    """What was drawn (for tests and callers): hands per strategy and the GUI handles."""

    hands: dict[str, dict[str, int]]  # strategy -> {"targets": K, "terminal": M}
    gui: dict[str, Any] = field(default_factory=dict)
    robots: dict[str, RobotNode] = field(default_factory=dict)
    stop: threading.Event = field(default_factory=threading.Event)


def _fmt(x: float | None) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.3f}"


def _outcome(s: StrategyRecord) -> str:
    if s.index is None:
        return "nothing executed"
    return "not executed" if s.success is None else ("success" if s.success else "failure")


def comparison_markdown(df: DecisionFile) -> str:
    names = list(df.strategies)
    rows = [
        "| | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
        "| chosen | "
        + " | ".join("–" if s.index is None else str(s.index) for s in df.strategies.values())
        + " |",
        "| score | " + " | ".join(_fmt(s.score) for s in df.strategies.values()) + " |",
        "| scored on | " + " | ".join(s.scored_on for s in df.strategies.values()) + " |",
        "| plan calls | " + " | ".join(str(s.plan_calls) for s in df.strategies.values()) + " |",
        "| reached + free | "
        + " | ".join(f"{int((s.reached & s.collision_free).sum())}/{s.k}" for s in df.strategies.values())
        + " |",
        "| paths checked | "
        + " | ".join(f"{int(s.checked.sum())}/{s.k}" for s in df.strategies.values())
        + " |",
        "| outcome | " + " | ".join(_outcome(s) for s in df.strategies.values()) + " |",
    ]
    reasons = [f"- **{s.name}**: {s.reason}" for s in df.strategies.values() if s.reason]
    return "\n".join(rows + ([""] + reasons if reasons else []))


def hands_markdown(s: StrategyRecord, n_terminal: int, max_rows: int = 12) -> str:
    lines = [f"**Hands ({s.name}): {s.k} targets, {n_terminal} terminal**", ""]
    lines += ["| k | score | reached | free |", "|---|---|---|---|"]
    order = np.argsort(-np.nan_to_num(s.scores, nan=-1.0), kind="stable")
    for k in order[:max_rows]:
        mark = " ◀" if s.index == k else ""
        lines.append(
            f"| {k}{mark} | {_fmt(float(s.scores[k]))} | {'yes' if s.reached[k] else 'no'} | "
            f"{_free(s, int(k))} |"
        )
    if s.k > max_rows:
        lines.append(f"| … {s.k - max_rows} more | | | |")
    return "\n".join(lines)


def _free(s: StrategyRecord, k: int) -> str:
    if not s.checked[k]:
        return "not checked" if s.planned[k] else "–"
    return "yes" if s.collision_free[k] else "no"


def _marker_colors(s: StrategyRecord) -> np.ndarray:
    c = np.tile(np.array(colors.UNKNOWN, np.uint8), (s.k, 1))
    c[s.planned & s.reached] = colors.REACHED
    c[s.planned & ~s.reached] = colors.STOPPED_SHORT
    c[s.checked & ~s.collision_free] = colors.IN_COLLISION
    return c


def _draw_strategy(
    server: Any, geo: RobotGeometry, s: StrategyRecord, root: str
) -> tuple[dict[str, int], dict[str, list[Any]]]:
    nodes: dict[str, list[Any]] = {"targets": [], "terminal": [], "status": []}
    nodes["targets"] = draw_hands(
        server,
        f"{root}/targets",
        geo,
        s.target_T_world_palm,
        s.target_theta_pre,
        np.tile(np.array(colors.TARGET_GHOST, np.uint8), (s.k, 1)),
        opacity=0.18,
    )
    term = s.has_terminal
    nodes["terminal"] = draw_hands(
        server,
        f"{root}/terminal",
        geo,
        s.terminal_T_world_palm[term],
        s.terminal_theta_hand[term],
        colors.score_colors(s.scores[term]),
    )
    # markers where each planned trajectory ends (the target where the terminal is unknown)
    ends = np.where(term[:, None], s.terminal_T_world_palm[:, :3, 3], s.target_T_world_palm[:, :3, 3])
    planned = s.planned
    if planned.any():
        nodes["status"].append(
            draw_markers(server, f"{root}/status", ends[planned], _marker_colors(s)[planned], 0.008)
        )
        short = planned & ~s.reached & term
        if short.any():
            seg = np.stack(
                [s.terminal_T_world_palm[short, :3, 3], s.target_T_world_palm[short, :3, 3]], axis=1
            )
            nodes["status"].append(
                server.scene.add_line_segments(
                    f"{root}/short_of_target",
                    seg.astype(np.float32),
                    colors=colors.STOPPED_SHORT,
                    thickness=1.5,
                    thickness_units="screen",
                )
            )
    return {"targets": s.k, "terminal": int(term.sum())}, nodes


def show_decision(server: Any, df: DecisionFile, robot: RobotModel | None = None) -> DecisionView:
    """Draw ``df`` on ``server`` and add its controls. Returns what was drawn."""
    robot = robot or RobotModel.lbr4_allegro()
    geo = RobotGeometry(robot)
    draw_scene(server, df.scene, df.cloud_world)
    c = df.cloud_world.mean(axis=0) if len(df.cloud_world) else df.T_world_object[:3, 3]
    server.initial_camera.look_at = tuple(c)
    server.initial_camera.position = tuple(c + np.array([0.75, -0.75, 0.55]))
    view = DecisionView(hands={})
    names = list(df.strategies)
    nodes: dict[str, dict[str, list[Any]]] = {}  # drawn when first shown

    def ensure_drawn(name: str) -> None:
        if name not in nodes:
            view.hands[name], nodes[name] = _draw_strategy(
                server, geo, df.strategies[name], f"/candidates/{name}"
            )

    for name, s in df.strategies.items():
        view.hands[name] = {"targets": s.k, "terminal": int(s.has_terminal.sum())}
    ensure_drawn(names[0])
    gui = server.gui
    gui.add_markdown(
        f"### Decision on {df.scene.object_name or 'an unknown object'}\n\n{comparison_markdown(df)}"
    )
    shown = gui.add_dropdown("candidates of", names, initial_value=names[0])
    show_targets = gui.add_checkbox("targets (ghosted)", True)
    show_terminal = gui.add_checkbox("terminal hands (by score)", True)
    legend = gui.add_markdown(
        "terminal: red = score 0 … green = 1; markers: green reached, orange stopped short "
        "(line to its target), magenta in collision"
    )
    hands_md = gui.add_markdown(hands_markdown(df.strategies[names[0]], view.hands[names[0]]["terminal"]))
    view.gui.update(shown=shown, legend=legend, hands=hands_md)

    def refresh(_: Any = None) -> None:
        ensure_drawn(str(shown.value))
        for name in nodes:
            on = name == shown.value
            for part, box in (("targets", show_targets), ("terminal", show_terminal), ("status", None)):
                for h in nodes[name][part]:
                    h.visible = on and (box is None or bool(box.value))
        hands_md.content = hands_markdown(df.strategies[shown.value], view.hands[shown.value]["terminal"])

    shown.on_update(refresh)
    show_targets.on_update(refresh)
    show_terminal.on_update(refresh)
    _add_trajectories(server, geo, df, view)
    refresh()
    return view


def _add_trajectories(server: Any, geo: RobotGeometry, df: DecisionFile, view: DecisionView) -> None:
    gui = server.gui
    chosen = {n: s for n, s in df.strategies.items() if s.trajectory is not None}
    if not chosen:
        RobotNode(server, "/robot/start", geo, df.T_world_base, opacity=0.5).set_q(df.q_start)
        gui.add_markdown("no strategy chose a trajectory: the robot is shown at q_start")
        return
    for n in chosen:
        view.robots[n] = RobotNode(server, f"/robot/{n}", geo, df.T_world_base, tint=colors.strategy_color(n))
    n_steps = max(len(s.trajectory) for s in chosen.values() if s.trajectory is not None)
    dt = max(s.dt for s in chosen.values())
    toggles = {n: gui.add_checkbox(f"robot: {n}'s choice", True) for n in chosen}
    slider = gui.add_slider("time step", 0, n_steps - 1, 1, n_steps - 1)
    play = gui.add_checkbox("play", False)
    view.gui.update(time=slider, play=play)

    def pose(_: Any = None) -> None:
        for n, s in chosen.items():
            assert s.trajectory is not None
            view.robots[n].set_q(s.trajectory[min(int(slider.value), len(s.trajectory) - 1)])
            view.robots[n].set_visible(bool(toggles[n].value))

    slider.on_update(pose)
    for t in toggles.values():
        t.on_update(pose)
    pose()

    def loop() -> None:
        while not view.stop.is_set():
            time.sleep(max(dt, 0.03))
            if play.value:
                slider.value = (int(slider.value) + 1) % n_steps

    threading.Thread(target=loop, daemon=True, name="fpte-view-play").start()
