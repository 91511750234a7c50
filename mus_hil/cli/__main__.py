import sys

from mus_hil.cli import main

sys.exit(main())
