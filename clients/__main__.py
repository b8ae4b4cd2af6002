import sys

from slipkb.clients.cli import main

sys.exit(main())
