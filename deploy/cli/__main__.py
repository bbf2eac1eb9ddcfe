"""`python -m deploy.cli ...` is `skyservo ...` (the edge units and tests call it so)."""
import sys

from deploy.cli.skyservo import main

sys.exit(main())
