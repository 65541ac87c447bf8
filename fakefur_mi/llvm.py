"""Whether Dr.Jit's LLVM backend can run Mitsuba's kernels on this machine."""

from __future__ import annotations

from typing import Optional

import drjit as dr

# LLVM releases before 17 cannot select x86 code for the fminimum / fmaximum
# intrinsics that Dr.Jit 1.5 emits, and abort the process ("LLVM ERROR: Cannot
# select ... fminimum") at the first kernel that uses dr.minimum.
MIN_LLVM = (17, 0, 0)


class LLVMError(RuntimeError):
    """The LLVM library that Dr.Jit found cannot run fakefur's kernels."""


def llvm_problem() -> Optional[str]:
    """One sentence saying why the LLVM backend cannot be used, or None if it can."""
    version = tuple(dr.detail.llvm_version())
    if not dr.has_backend(dr.JitBackend.LLVM) or version[0] < 0:
        return ('Dr.Jit found no LLVM library, so the llvm_* variants cannot run: '
                'install it (Debian: apt-get install libllvm19) or set DRJIT_LIBLLVM_PATH.')
    if version < MIN_LLVM:
        found = '.'.join(str(v) for v in version)
        need = '.'.join(str(v) for v in MIN_LLVM[:1])
        return (f'Dr.Jit is using LLVM {found}, which aborts on the fminimum '
                f'instruction that its kernels use; install LLVM {need} or newer '
                f'(Debian: apt-get install libllvm19) or point DRJIT_LIBLLVM_PATH at it.')
    return None


def check_llvm(variant: str) -> None:
    """Raise LLVMError with one clear sentence if ``variant`` needs a usable LLVM."""
    if variant is not None and variant.startswith('llvm_'):
        problem = llvm_problem()
        if problem is not None:
            raise LLVMError('fakefur: ' + problem)
