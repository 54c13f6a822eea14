import sys

from pdcmap.cli import main

sys.exit(main())
