# The checks .ci/run runs, before every commit: pip install pre-commit && pre-commit install
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy (ringsumo, optimizer)
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
