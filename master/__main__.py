import sys

from master.node import main

sys.exit(main())
