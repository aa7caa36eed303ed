"""The CPU feature flags and the bf16-units decision, read from cpuinfo files as x86 and Arm write them."""

from __future__ import annotations

from pathlib import Path

import pytest

from bdtrack.utils.env import cpu_flags, cpu_has_bf16_units

EPYC_AVX2 = "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx avx2 fma\n"
SAPPHIRE_RAPIDS = "processor\t: 0\nflags\t\t: avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n"
NEOVERSE_V2 = "processor\t: 0\nFeatures\t: fp asimd sve bf16 i8mm\n"


@pytest.mark.parametrize(
    ("text", "units"), [(EPYC_AVX2, False), (SAPPHIRE_RAPIDS, True), (NEOVERSE_V2, True), ("", False)]
)
def test_bf16_units_from_cpuinfo(tmp_path: Path, text: str, units: bool) -> None:
    path = tmp_path / "cpuinfo"
    path.write_text(text)
    flags = cpu_flags(str(path))
    assert cpu_has_bf16_units(flags) is units
    assert ("avx2" in flags) == ("avx2" in text)


def test_no_cpuinfo_means_no_flags(tmp_path: Path) -> None:
    assert cpu_flags(str(tmp_path / "missing")) == set()
