import sys

from navhd_bringup.cli import main

sys.exit(main())
