"""``python -m dpik worker``: one worker of a runtime (what a pip install
offers in place of the ``dpik`` binary's ``dpik worker``).

- ``python -m dpik worker``: a worker process of a runtime placed on
  processes (``placement="processes:N"``); the runtime starts it and gives it
  its part on standard input.
- ``python -m dpik worker --zenoh-listen ENDPOINT [--zenoh-connect ENDPOINT]...``:
  serves runtimes whose placement file names ``ENDPOINT``, one after another.
"""

import argparse
import sys

from ._dpik import _serve, _worker_main


def main(argv):
    parser = argparse.ArgumentParser(prog="python -m dpik")
    sub = parser.add_subparsers(dest="command", required=True)
    worker = sub.add_parser("worker", help="run one worker of a runtime")
    worker.add_argument("--zenoh-listen", metavar="ENDPOINT")
    worker.add_argument("--zenoh-connect", metavar="ENDPOINT", action="append", default=[])
    args = parser.parse_args(argv)
    if args.zenoh_listen is None:
        if args.zenoh_connect:
            parser.error("--zenoh-connect needs --zenoh-listen")
        return _worker_main()
    return _serve(args.zenoh_listen, args.zenoh_connect)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
