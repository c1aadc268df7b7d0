"""PlatformIO test runner for `test_framework = custom`: GoogleTest from Debian.

pio's own GoogleTest runner would add `google/googletest` from the PlatformIO
registry as a library dependency; this project links the system's libgtest
(Debian's libgtest-dev) instead, via -lgtest -lgtest_main in platformio.ini, so
this subclass drops that dependency and keeps pio's GoogleTest output parser.

It also echoes the test program's raw output (GoogleTest's report, sanitizer
reports), which pio hides without -v, and ends each suite with a plain
"gtest: N passed, N failed" line before pio's own summary.
"""

import click

from platformio.test.result import TestStatus
from platformio.test.runners.googletest import GoogletestTestRunner


class CustomTestRunner(GoogletestTestRunner):
    EXTRA_LIB_DEPS = None  # libgtest comes from the system, not the registry

    def on_testing_line_output(self, line):
        click.echo(line, nl=False)
        test_case = self._tc_parser.parse(line)
        if test_case:
            self.test_suite.add_case(test_case)
        if "Global test environment tear-down" in line:
            self.test_suite.on_finish()

    def teardown(self):
        cases = self.test_suite.cases
        if not cases:  # e.g. --without-testing
            return
        passed = sum(1 for c in cases if c.status == TestStatus.PASSED)
        failed = sum(
            1 for c in cases if c.status in (TestStatus.FAILED, TestStatus.ERRORED)
        )
        click.echo(f"gtest: {passed} passed, {failed} failed")
