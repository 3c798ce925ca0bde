"""showharness-drake: Show-Harness as a Drake systems diagram."""

__version__ = "0.1.0"
