// Compiling a region of a file for one ISA, with GCC or clang: the SIMD
// kernels are built for baseline x86-64 and each ISA's code is compiled under
// its own target (the kernels table picks one at run time).
//   TRAJROBUST_TARGET_PUSH("avx2,fma") ... TRAJROBUST_TARGET_POP()
// GCC: #pragma GCC push_options / target / pop_options. clang ignores those
// and takes the target as an attribute on every function in the region.
#pragma once

#define TRAJROBUST_PRAGMA(x) _Pragma(#x)
#if defined(__clang__)
#define TRAJROBUST_TARGET_PUSH(isa) TRAJROBUST_PRAGMA(clang attribute push(__attribute__((target(isa))), apply_to = function))
#define TRAJROBUST_TARGET_POP() TRAJROBUST_PRAGMA(clang attribute pop)
#else
#define TRAJROBUST_TARGET_PUSH(isa) TRAJROBUST_PRAGMA(GCC push_options) TRAJROBUST_PRAGMA(GCC target(isa))
#define TRAJROBUST_TARGET_POP() TRAJROBUST_PRAGMA(GCC pop_options)
#endif
