import sys

from wsweep.cli import main

sys.exit(main())
