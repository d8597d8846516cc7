import sys

from pmol.cli import main

sys.exit(main())
