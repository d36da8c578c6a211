#!/bin/sh
# Checks that the per-level kernel units (core/nn/internal/kernels_<level>.cc) define
# no symbol the linker could merge with baseline code: only their KernelTable getter
# and their own renamed copy of Eigen (nanotune_eigen_<level>). An inline function or
# template they shared with baseline units could otherwise be linked to the AVX-512
# copy and run on a CPU without it. Usage: check_isa_symbols.sh OBJECT...
status=0
found=0
for object in "$@"; do
  case "$object" in
    *kernels_avx512.cc.o|*kernels_avx2.cc.o|*kernels_portable.cc.o) ;;
    *) continue ;;
  esac
  found=$((found + 1))
  shared=$(nm -g --defined-only "$object" | awk '{print $NF}' |
           grep -v -e 'KernelTableEv$' -e 'nanotune_eigen_' -e '^DW\.ref\.__gxx_personality_v0$')
  if [ -n "$shared" ]; then
    echo "$object defines symbols other units may also define:"
    echo "$shared" | c++filt | sed 's/^/  /'
    status=1
  fi
done
if [ "$found" -ne 3 ]; then
  echo "expected the 3 kernel units among the objects, found $found"
  status=1
fi
[ "$status" -eq 0 ] && echo "isa symbols: ok ($found kernel units)"
exit $status
