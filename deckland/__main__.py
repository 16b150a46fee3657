import sys

from deckland.cli import main

sys.exit(main())
