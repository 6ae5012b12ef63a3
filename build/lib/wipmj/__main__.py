import sys

from wipmj.cli import main

sys.exit(main())
