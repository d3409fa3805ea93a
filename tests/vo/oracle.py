"""The flow oracle now lives in the package (:mod:`salientvo.eval.oracle`); re-exported here."""

from salientvo.eval.oracle import FlowOracle

__all__ = ["FlowOracle"]
