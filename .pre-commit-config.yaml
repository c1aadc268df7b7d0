# pre-commit (pinned in the dev extra): `.venv/bin/pre-commit install` once, then every `git commit` runs
# these on the staged files. Local hooks with the venv's own tools (make setup provisions them), so no
# network is needed: the same ruff and mypy that `make lint` runs, with pyproject.toml's settings.
#
# The same checks as `make lint`: ruff check, ruff format --check, mypy, and clang-format of the firmware.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
        files: ^(host|benchmarks|tests|tools|firmware/fuzz)/
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
        files: ^(host|benchmarks|tests|tools|firmware/fuzz)/
      - id: mypy
        name: mypy (the files of pyproject.toml's [tool.mypy])
        entry: .venv/bin/mypy
        language: system
        types: [python]
        files: ^host/
        pass_filenames: false
      - id: clang-format
        name: clang-format check (firmware/src, firmware/test)
        entry: clang-format --dry-run -Werror
        language: system
        types_or: [c++, c]
        files: ^firmware/(src|test)/
