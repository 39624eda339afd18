import sys

from stt_offboard.cli import main

sys.exit(main())
