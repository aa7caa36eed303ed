"""``bdtrack pick SOURCE``: choose the init box on the first frame in a web browser, get the track command."""

from __future__ import annotations

import argparse

from bdtrack.cli.options import add_command, non_negative_int, output_file


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "pick",
        help="pick the init box on the first frame in a web browser (no desktop OpenCV needed)",
        description="Serve the first frame of SOURCE on a local page (127.0.0.1 only), where you drag a box "
        "around the target; then print the --init value and the 'bdtrack track' command, and with --save "
        "write the box to a file for '--init @FILE'. On a remote machine, forward the port: "
        "ssh -L PORT:127.0.0.1:PORT HOST.",
        examples=[
            "bdtrack pick video.mp4",
            "bdtrack pick frames/ --save init.txt --port 8765 && bdtrack track frames/ --init @init.txt",
        ],
    )
    p.add_argument("source", help="video file, folder of frames, or camera index (0, 1, ...)")
    p.add_argument("--save", type=output_file, metavar="FILE", help="also write the box here (x,y,w,h)")
    p.add_argument("--port", type=non_negative_int, default=0, help="port on 127.0.0.1 (default 0: a free one)")
    p.add_argument(
        "--timeout", type=non_negative_int, default=0, help="give up after this many seconds (default 0: never)"
    )
    p.add_argument("--open", action="store_true", help="open the page in this machine's web browser")
    p.set_defaults(func=run)


def track_command(source: str, init: str) -> str:
    import shlex

    return f"bdtrack track {shlex.quote(source)} --init {shlex.quote(init)}"


def run(args: argparse.Namespace) -> int:
    import time

    from bdtrack.data.annotations import format_box, write_boxes
    from bdtrack.tracking.picker import BoxPicker
    from bdtrack.tracking.video import FrameSource
    from bdtrack.utils.signals import stop_on_signals

    source = FrameSource(args.source)
    try:
        name, frame = next(iter(source))
    finally:
        source.close()
    init = f"@{args.save}" if args.save else None
    with BoxPicker(
        frame, f"{args.source} ({name})", lambda box: track_command(args.source, init or box), args.port
    ) as picker:
        print(f"open {picker.url} in a web browser and drag a box around the target (Ctrl-C to stop)", flush=True)
        if args.open:
            import webbrowser

            webbrowser.open(picker.url)
        deadline = time.monotonic() + args.timeout if args.timeout else None
        with stop_on_signals() as stop:
            while picker.wait(0.2) is None and not stop:
                if deadline is not None and time.monotonic() > deadline:
                    raise TimeoutError(f"no box was picked within --timeout {args.timeout} s at {picker.url}")
    if stop:
        print(f"stopped by {stop.name}; no box picked")
        return 128 + stop.signum
    box = format_box(picker.box)
    print(f"--init {box}")
    if args.save:
        write_boxes(args.save, picker.box[None])
        print(f"box written to {args.save}")
    print(track_command(args.source, init or box))
    return 0
