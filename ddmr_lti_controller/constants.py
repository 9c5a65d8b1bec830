"""
Constants the whole package shares, each written once.

Units
    :data:`NS_PER_S`: nanoseconds per second, the unit of ROS stamps
    (``builtin_interfaces/Time``) and of every ``*_ns`` integer here.
Exit codes of every executable (the nodes, ``ddmr-synthesize``, ``ddmr-evaluate``,
``ddmr-demo``, ``ddmr-trigger``, ``ddmr-reference``)
    :data:`EXIT_OK` (0) done; :data:`EXIT_FAILED` (1) the work was tried and failed or was
    refused (a synthesis that diverged, a service that answered ``success: false``);
    :data:`EXIT_BAD_INPUT` (2) it could not start: a bad file, argument or parameter, or
    a service that is not there to ask.
Synthesis defaults a scenario file reads
    :data:`SPECTRAL_RADIUS_MAX`: the largest spectral radius of the nominal loop
    linearised along the reference that the default synthesis keeps (:mod:`.stability`).
"""

NS_PER_S = 1_000_000_000

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2

SPECTRAL_RADIUS_MAX = 0.98
