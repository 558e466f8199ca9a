raise ImportError("failbench_broken needs libimaginary, which is not installed")
