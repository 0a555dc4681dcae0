# The checks of `make lint`, run by git before each commit; install with `make hooks`.
# Local hooks call the tools pinned in requirements-dev.txt from .venv, so the hooks and
# `make lint` cannot disagree and pre-commit downloads nothing.
# `make hooks` installs both: the checks below before each commit, and the subject rule
# of CONTRIBUTING.md on each commit message.
default_install_hook_types: [pre-commit, commit-msg]
default_stages: [pre-commit]
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy
        # The files of [tool.mypy] in pyproject.toml, as `make lint` checks them: mypy
        # needs the whole program to check one changed file against the rest.
        entry: .venv/bin/mypy
        language: system
        types_or: [python, pyi]
        pass_filenames: false
      - id: commit-subject
        name: commit subject <= 72 characters, then a blank line
        entry: .venv/bin/python -m test.support.commits
        language: system
        stages: [commit-msg]
