"""``python -m ti_tendon.finger``: draw the network figure (see `draw.main`)."""
from .draw import main

raise SystemExit(main())
