"""The line that installs an optional extra, for the error of a feature that
needs one (README "What each feature needs"): the wheel's pip line first, a
clone's editable install beside it."""


def install_hint(extra: str) -> str:
    return f"pip install 'showharness-drake[{extra}]' (from a clone: pip install -e '.[{extra}]')"
