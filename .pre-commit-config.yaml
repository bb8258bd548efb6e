# Git hooks that run the project's own checks with the tools installed in .venv (the dev
# extras), so nothing is fetched at commit time. Enable once with `.venv/bin/pre-commit install`.
# The same checks run in scripts/lint.sh, which scripts/test.sh and CI run.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        # formats the staged files; the commit stops so that you can look and re-add them
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy
        # the whole configured set (pyproject.toml), as a change can break its callers
        entry: .venv/bin/mypy
        language: system
        types_or: [python, pyi]
        pass_filenames: false
