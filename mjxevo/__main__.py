import sys

from mjxevo.cli import main

sys.exit(main())
