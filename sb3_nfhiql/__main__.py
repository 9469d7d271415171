"""``python -m sb3_nfhiql ...``: the ``sb3-nfhiql`` command (:func:`sb3_nfhiql.cli.main`), exit status included."""

from __future__ import annotations

import sys

from sb3_nfhiql.cli import main

if __name__ == "__main__":  # importing the module (a docs build, a layer check) must not run the command
    sys.exit(main())
