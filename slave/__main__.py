import sys

from slave.node import main

sys.exit(main())
