"""Timing allowances shared by the hardware tests (driver, emulator, runner)."""

# Margin of the fault deadlines over the bounds the protocol and the issue state (watchdog
# 50 ms + one period, link lost 20 periods, exit within 2 s): a loaded 2-core CI machine,
# where a plain 10 ms `select` loop was measured waking up to 80 ms late.
MARGIN = 0.15

# Tests whose subject is not the watchdog arm it at CALM_WATCHDOG_MS: a host process
# descheduled for more than 50 ms on a loaded CI machine would trip the default first.
CALM_WATCHDOG_MS = 500
