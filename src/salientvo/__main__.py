import sys

from salientvo.cli.main import main

sys.exit(main())
