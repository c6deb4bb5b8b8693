"""The node's spin loop: a signal's shutdown racing rclpy's executor is a clean stop, other rcl errors are not."""

from __future__ import annotations

import os

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from maskmvs_ros.node import spin_until_shutdown

DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the run's own domain (the Makefile or the caller sets it)


class _WaitSetOn(SingleThreadedExecutor):
    """An executor whose next wait set is made on ``wait_context`` after ``shut`` is shut down (rcl's own error)."""

    def __init__(self, context: Context, shut: Context, wait_context: Context) -> None:
        super().__init__(context=context)
        self.shut, self.wait_context = shut, wait_context

    def spin_once(self, timeout_sec: float | None = None) -> None:
        self.shut.shutdown()  # as rclpy's SIGINT / SIGTERM handler does, after the executor checked the context
        with self.wait_context.handle:
            _rclpy.WaitSet(0, 0, 0, 0, 0, 0, self.wait_context.handle)


def _context() -> Context:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    return ctx


def test_a_shutdown_between_check_and_wait_set_is_a_clean_stop() -> None:
    """The CI failure of session 12 (``test_signal_exits_cleanly_while_streaming[SIGINT]``): rclpy raised
    ``RCLError: the given context is not valid`` from ``executor.spin()``; with the context down it returns.
    """
    ctx = _context()
    spin_until_shutdown(_WaitSetOn(ctx, ctx, ctx), ctx)
    assert not ctx.ok()


def test_an_rcl_error_with_the_context_up_propagates() -> None:
    ctx, other = _context(), _context()
    try:
        with pytest.raises(_rclpy.RCLError, match="context is not valid"):
            spin_until_shutdown(_WaitSetOn(ctx, other, other), ctx)
        assert ctx.ok()
    finally:
        ctx.try_shutdown()
