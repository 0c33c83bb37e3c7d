"""`fpte view decision FILE | data DIR | robot | example OUT`: the browser viewer (viser).

Thin: the views live in `fpte.viewer`, imported only when the command runs, so fpte works without
the ``viewer`` extra."""

from __future__ import annotations

import argparse
import time

from fpte.cli._common import write_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="browse decisions, datasets and the robot in a browser (fpte[viewer])")
    vs = p.add_subparsers(dest="what", required=True)

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
        q.add_argument("--port", type=int, default=8080)
        q.add_argument("--screenshot", default=None, help="save a headless-Chromium PNG and exit")
        q.add_argument("--json", default=None, help="write the timings (time to first frame) as JSON")
        q.set_defaults(func=run)

    common(vs.add_parser("decision", help="a saved decision file (.npz)"))
    vs.choices["decision"].add_argument("file")
    common(vs.add_parser("data", help="a dataset directory: scenes, clouds, BPS, attempts by label"))
    vs.choices["data"].add_argument("dir")
    common(vs.add_parser("robot", help="the robot with joint sliders and collision spheres"))
    ex = vs.add_parser("example", help="run a real decision (heuristic, untrained evaluator) into a file")
    ex.add_argument("out")
    ex.add_argument("--object", default="box_01")
    ex.add_argument("--k", type=int, default=16)
    ex.add_argument("--planner", default="fabrics")
    ex.add_argument("--seed", type=int, default=0)
    ex.set_defaults(func=run_example)


def run_example(args: argparse.Namespace) -> int:
    from fpte.pipeline.example_decision import write_example_decision

    out = write_example_decision(
        args.out, object_name=args.object, k=args.k, planner=args.planner, seed=args.seed
    )
    print(f"decision file: {out}")
    return 0


def run(args: argparse.Namespace) -> int:
    from fpte.viewer.server import start_server, url

    t0 = time.perf_counter()
    if args.what == "decision":
        from fpte.pipeline.decision_file import load_decision_file
        from fpte.viewer.decision_view import show_decision

        df = load_decision_file(args.file)  # before the server: a bad file fails fast
        server = start_server(args.host, args.port)
        view = show_decision(server, df)
        wait = f"Hands ({next(iter(df.strategies))})"
        what = ", ".join(
            f"{n}: {h['targets']} targets, {h['terminal']} terminal" for n, h in view.hands.items()
        )
    elif args.what == "data":
        from fpte.data.dataset import open_dataset
        from fpte.viewer.data_view import show_data

        open_dataset(args.dir)
        server = start_server(args.host, args.port)
        try:
            dv = show_data(server, args.dir)
        except Exception:
            server.stop()
            raise
        wait, what = "hands:", f"{dv.n_scenes} scenes"
    else:
        from fpte.viewer.robot_view import show_robot

        server = start_server(args.host, args.port)
        rv = show_robot(server)
        wait, what = "collision spheres", f"{rv.n_joints} joints, {rv.n_spheres} spheres"
    t_server = time.perf_counter() - t0
    print(f"fpte view {args.what}: {what}; scene built in {t_server:.2f} s at {url(server)}")
    try:
        if args.screenshot:
            from fpte.viewer.screenshot import screenshot

            shot = screenshot(url(server), args.screenshot, wait)
            total = t_server + shot.seconds_to_frame
            print(
                f"screenshot {shot.path}: first frame {shot.seconds_to_frame:.2f} s after opening the page, "
                f"{total:.2f} s after the command started"
            )
            if shot.external_requests:
                print(
                    f"warning: the page asked for {len(shot.external_requests)} external resources (refused)"
                )
            write_json(
                args.json,
                {
                    "what": args.what,
                    "scene_build_s": t_server,
                    "page_to_first_frame_s": shot.seconds_to_frame,
                    "command_to_first_frame_s": total,
                    "external_requests": list(shot.external_requests),
                },
            )
            return 0
        print("open it in a browser; Ctrl-C stops")
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        return 0
    finally:
        server.stop()
