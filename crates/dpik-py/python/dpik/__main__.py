"""``python -m dpik worker``: one worker process of a runtime placed on
processes (``placement="processes:N"``). The runtime starts it and gives it
its part of the structure on standard input; nobody else needs to."""

import sys

from ._dpik import _worker_main

if __name__ == "__main__":
    if sys.argv[1:] != ["worker"]:
        sys.exit("usage: python -m dpik worker  (started by dpik.Runtime, placement='processes:N')")
    sys.exit(_worker_main())
