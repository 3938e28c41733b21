# pre-commit hooks: the same checks as .ci/lint.sh, on the staged files.
#   pip install pre-commit ruff mypy && pre-commit install
# The hooks run the ruff and mypy of the environment (language: system), so they agree with CI
# and need no download of hook repositories (this project's machines reach PyPI only).  `ruff format` is not a hook yet: the tree has not
# been formatted with it.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (lint, E/F/W/I, settings in pyproject.toml)
        entry: python -m ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (core package, settings in pyproject.toml)
        # the file list is pyproject's [tool.mypy] files, whatever is staged
        entry: python -m mypy
        language: system
        pass_filenames: false
        files: ^qftsynth/(expr|structures|plants|specs|problem|design)\.py$|^qftsynth/check/
