import sys

from vibsand.cli.main import main

sys.exit(main())
