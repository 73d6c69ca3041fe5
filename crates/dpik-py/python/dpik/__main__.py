"""``python -m dpik worker``: one worker of a runtime (what a pip install
offers in place of the ``dpik`` binary's ``dpik worker``).

- ``python -m dpik worker``: a worker process of a runtime placed on
  processes (``placement="processes:N"``); the runtime starts it and gives it
  its part on standard input.
- ``python -m dpik worker --zenoh-listen ENDPOINT [--zenoh-connect ENDPOINT]...``:
  serves runtimes whose placement file names ``ENDPOINT``, one after another.
- ``python -m dpik modules run FILE [--plug PARENT:CONNECTOR] [--zenoh-listen
  ENDPOINT]... [--zenoh-connect ENDPOINT]...``: one module process (what
  ``dpik modules run`` does); ``dpik.Runtime.connect`` finds it.
- ``python -m dpik modules split ROBOT.urdf DIR [--prefix P]``: module files
  and ``DIR/plugs.toml`` (``dpik.split_modules``).
"""

import argparse
import sys

from ._dpik import _module_run, _serve, _worker_main, split_modules


def main(argv):
    parser = argparse.ArgumentParser(prog="python -m dpik")
    sub = parser.add_subparsers(dest="command", required=True)
    worker = sub.add_parser("worker", help="run one worker of a runtime")
    worker.add_argument("--zenoh-listen", metavar="ENDPOINT")
    worker.add_argument("--zenoh-connect", metavar="ENDPOINT", action="append", default=[])
    modules = sub.add_parser("modules", help="module files and module processes")
    msub = modules.add_subparsers(dest="modules_command", required=True)
    run = msub.add_parser("run", help="run one module")
    run.add_argument("file", metavar="FILE")
    run.add_argument("--plug", metavar="PARENT:CONNECTOR")
    run.add_argument("--zenoh-listen", metavar="ENDPOINT", action="append", default=[])
    run.add_argument("--zenoh-connect", metavar="ENDPOINT", action="append", default=[])
    split = msub.add_parser("split", help="cut a URDF into module files")
    split.add_argument("urdf", metavar="ROBOT.urdf")
    split.add_argument("dir", metavar="DIR")
    split.add_argument("--prefix", default="")
    args = parser.parse_args(argv)
    if args.command == "modules":
        if args.modules_command == "run":
            return _module_run(args.file, args.plug, args.zenoh_listen, args.zenoh_connect)
        names = split_modules(args.urdf, args.dir, args.prefix)
        print(f"{len(names)} module(s) in {args.dir} (base '{names[0]}')")
        return 0
    if args.zenoh_listen is None:
        if args.zenoh_connect:
            parser.error("--zenoh-connect needs --zenoh-listen")
        return _worker_main()
    return _serve(args.zenoh_listen, args.zenoh_connect)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
