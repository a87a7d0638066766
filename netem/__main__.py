import sys

from netem.node import main

sys.exit(main())
