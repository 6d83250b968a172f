# Table of contents. notebooks/ and docs/ are symbolic links to the repository's folders.
format: jb-book
root: intro
parts:
  - caption: Getting started
    chapters:
      - file: docs/quickstart
      - file: docs/scenarios
      - file: docs/reproduction
      - file: docs/troubleshooting
  - caption: Course notebooks
    chapters:
      - file: course_guide
      - file: notebooks/01_servo_and_friction
      - file: notebooks/02_adaptive_laws
      - file: notebooks/03_robustness
      - file: notebooks/04_finite_time
      - file: notebooks/05_excitation_identifiability
      - file: notebooks/06_linearised_analysis
      - file: notebooks/07_checking_the_proofs
      - file: notebooks/08_turntable_lab
  - caption: The proofs
    chapters:
      - file: docs/derivations
      - file: derivations_report
      - file: errata
  - caption: Analysis and the lab
    chapters:
      - file: docs/analysis
      - file: docs/law_comparison
      - file: docs/lab
      - file: docs/protocol
      - file: docs/firmware
  - caption: Reference
    chapters:
      - file: api
