import sys

from world.broker.process import main

sys.exit(main())
