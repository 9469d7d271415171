import sys

from sb3_nfhiql.cli import main

sys.exit(main())
