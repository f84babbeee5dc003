"""Errors that mean "the user gave us something wrong": reported in one line, exit code 2."""

from __future__ import annotations


class BadInput(ValueError):
    """Invalid configuration, flag, task name or file. The message is the whole report."""
