// Replaces pythonfmu 0.7.0 src/pythonfmu/PyState.hpp for drc-cosim.
//
// pythonfmu 0.7 keeps the interpreter's owner in a static std::shared_ptr<PyState> and resets it from an
// __attribute__((destructor)) function. At process exit the C++ runtime destroys the static shared_ptr
// first (its destructor is registered with __cxa_atexit, which runs before the ELF fini functions), then
// the fini function assigns nullptr to the destroyed shared_ptr: it reads and decrements the freed
// control block (valgrind: "Invalid read of size 8 ... finalizePythonInterpreter ... block free'd by
// __run_exit_handlers"). Depending on what the allocator left in that block, the process survives or
// aborts ("corrupted double-linked list", "free(): corrupted unsorted chunks"). The library is never
// unloaded before exit (its STB_GNU_UNIQUE symbols make glibc keep it, and this build links it with
// -z nodelete on purpose), so every process that loaded it took the exit path.
//
// This version has no static object with a destructor and never finalizes the interpreter:
// * in a Python host the interpreter belongs to the host (pythonfmu never finalized it there either);
// * in a host without Python the library starts the interpreter on first fmi2Instantiate and leaves it
//   running until the process ends. Finalizing it when the library is unloaded cannot be undone
//   (numpy and most extension modules cannot be imported again by a second Py_Initialize), so the
//   library is linked with -z nodelete and the interpreter lives as long as the process.
#ifndef PYTHONFMU_PYTHONSTATE_HPP
#define PYTHONFMU_PYTHONSTATE_HPP

#include <Python.h>
#include <dlfcn.h>
#include <mutex>

namespace pythonfmu
{

// Start the embedded interpreter if the process has none; then release the GIL so that every FMI call
// takes it with PyGILState_Ensure, on whichever thread the host calls from.
inline void ensurePython()
{
    static std::once_flag once; // trivially destructible: nothing runs at exit
    std::call_once(once, [] {
        if (!Py_IsInitialized()) {
            // A host without Python: libpython came in as this library's (auxiliary) dependency, local to
            // it when the host used RTLD_LOCAL. Extension modules (math, numpy) do not link libpython and
            // look its symbols up in the global scope, so promote the loaded libpython to RTLD_GLOBAL.
            Dl_info info;
            if (dladdr(reinterpret_cast<void*>(&Py_IsInitialized), &info) != 0 && info.dli_fname != nullptr) {
                dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL); // handle kept: never closed
            }
            Py_InitializeEx(0); // 0: leave the host's signal handlers (SIGINT, ...) alone
            PyEval_SaveThread();
        }
    });
}

} // namespace pythonfmu

#endif //PYTHONFMU_PYTHONSTATE_HPP
