"""servolab's test suite: one folder per layer of the package, as a reader meets them.

``kernels/`` the equations · ``scenarios/`` presets and validation · ``engines/`` the fast,
sampled-data and digital engines, their agreement, the independent references and the
compiled-code cache · ``simulation/`` sweeps · ``blocks/`` the python-control face ·
``analysis/`` · ``hardware/`` protocol, emulator, driver, runner, firmware, lab faults ·
``course/`` · ``derivations/`` · ``reproduction/`` figures, the paper's claims, experiments,
provenance · ``cli/`` · ``docs/`` the book, the notebooks and the statements of docs/ ·
``project/`` lint and the suite's own rules · ``support/`` code the tests share (imported as
``tests.support.<module>``; each folder is a package, so that the repository's root is on
the path and no test folder shadows a package such as ``derivations``). No two test files
share a file name (``tests/support/suite_rules.py`` names them by it).
"""
