import sys

from skinviz.cli import main

sys.exit(main())
