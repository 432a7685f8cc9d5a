"""The machine a figure is measured on: its model, cores and widest vector unit."""

from rrlfd.machine import describe_cpu, machine_name


def test_the_machine_is_named_with_its_widest_vector_unit():
    def cpuinfo(flags: str) -> str:
        cpu = f"processor\t: {{}}\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 {flags}\n\n"
        return cpu.format(0) + cpu.format(1)

    assert describe_cpu(cpuinfo("avx2 avx512f avx512_bf16"), "x86_64", 2) == "AMD EPYC, 2 cores, AVX-512 BF16"
    assert describe_cpu(cpuinfo("avx2 avx512f"), "x86_64", 2) == "AMD EPYC, 2 cores, AVX-512"
    assert describe_cpu(cpuinfo("avx2"), "x86_64", 2) == "AMD EPYC, 2 cores, AVX2"
    assert describe_cpu(cpuinfo("avx2 amx_bf16 avx512_bf16"), "x86_64", 4) == "AMD EPYC, 4 cores, AMX"
    assert describe_cpu("", "arm64", 8) == "arm64, 8 cores"  # no /proc/cpuinfo: the platform's name
    assert machine_name().split(", ")[1].endswith("cores")
