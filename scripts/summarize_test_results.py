"""Print one closing line over every JUnit XML file of a test run.

Reads `<base>/*/pytest.xml` (pytest: workspace and ament_python packages)
and `<base>/*/test_results/**/*.xml` (ament_cmake tests). The last line is
`tests: N passed, N failed, N skipped`; failures include errors.
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path


def count(path: Path) -> tuple[int, int, int]:
    """(total, failed, skipped) of one JUnit file; errors count as failed."""
    root = ET.parse(path).getroot()
    suites = [root] if root.tag == "testsuite" else list(root.iter("testsuite"))
    total = failed = skipped = 0
    for suite in suites:
        total += int(suite.get("tests", 0))
        failed += int(suite.get("failures", 0)) + int(suite.get("errors", 0))
        skipped += int(suite.get("skipped", 0))
    return total, failed, skipped


def main() -> int:
    """Print per-file counts and the closing line."""
    base = Path(sys.argv[1])
    files = sorted(base.glob("*/pytest.xml")) + sorted(base.glob("*/test_results/**/*.xml"))
    totals = [0, 0, 0]
    for path in files:
        numbers = count(path)
        totals = [a + b for a, b in zip(totals, numbers, strict=True)]
        print(f"  {path}: {numbers[0]} tests, {numbers[1]} failed, {numbers[2]} skipped")
    total, failed, skipped = totals
    print(f"tests: {total - failed - skipped} passed, {failed} failed, {skipped} skipped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
