"""The host record that wall times in summary.json and the benchmarks' JSON carry."""

from __future__ import annotations

import os
import platform

from common.host import cpu_model, host


def test_cpu_model_is_the_first_model_name(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 9B14\n\n"
                    "processor\t: 1\nmodel name\t: Other CPU\n")
    assert cpu_model(info) == "AMD EPYC 9B14"
    record = host(info)
    assert record["machine"] == f"{platform.system()} {platform.machine()}, AMD EPYC 9B14"
    assert record["cpu_count"] == os.cpu_count()


def test_cpu_model_without_cpuinfo_falls_back_to_platform(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t:   \n")          # an empty model name is no model
    assert cpu_model(info) == (platform.processor() or platform.machine())
    assert cpu_model(tmp_path / "missing") == (platform.processor() or platform.machine())
