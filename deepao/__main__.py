import sys

from deepao.cli import main

sys.exit(main())
