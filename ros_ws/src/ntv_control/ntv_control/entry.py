"""The ``tilt_controller_node`` executable: stop signals are taken before the node's imports
(:mod:`ntv_bag.early_signals`), so a launch system's SIGINT during start-up is a clean
exit too."""
import sys

from ntv_bag import early_signals


def tilt_controller_node() -> None:
    early_signals.install()
    from ntv_control.tilt_controller_node import main
    sys.exit(main())
