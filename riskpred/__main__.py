import sys

from riskpred.cli import main

sys.exit(main())
