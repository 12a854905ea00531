"""The machine a figure names: model name, CPU family and model, cores."""

from __future__ import annotations

from emdb_kg.machine import cpu_fields, cpu_name, has_avx512

ZEN3 = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 25
model\t\t: 1
model name\t: AMD EPYC
flags\t\t: fpu vme avx2 sha_ni

processor\t: 1
vendor_id\t: AuthenticAMD
cpu family\t: 26
model\t\t: 2
model name\t: another name
flags\t\t: fpu avx512f
"""

ARM = """processor\t: 0
BogoMIPS\t: 50.00
Features\t: fp asimd evtstrm
CPU implementer\t: 0x41
CPU part\t: 0xd0c
"""


def test_the_first_processor_is_named_by_family_model_and_cores() -> None:
    assert cpu_name(ZEN3, cores=2) == "AMD EPYC, CPU family 25, model 1, 2 cores"
    assert cpu_name(ZEN3, cores=1) == "AMD EPYC, CPU family 25, model 1, 1 core"
    assert cpu_fields(ZEN3)["model name"] == "AMD EPYC"  # not the second processor's


def test_avx512_is_read_from_the_first_processors_flags() -> None:
    assert not has_avx512(ZEN3)
    assert has_avx512(ZEN3.replace("avx2 sha_ni", "avx2 avx512f"))


def test_a_processor_without_a_family_keeps_what_it_reports() -> None:
    name = cpu_name(ARM, cores=4)
    assert "CPU family" not in name and name.endswith(", 4 cores")
    assert cpu_fields(ARM)["CPU part"] == "0xd0c"


def test_this_machine_is_named() -> None:
    name = cpu_name()
    assert name and "core" in name
