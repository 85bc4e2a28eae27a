/*
 * A stand-in of CPython's python3.dll for tests/test_win64_shim.py: the two
 * functions the status shim calls in the process's Python, and a counter
 * the test host reads.
 */
#include <windows.h>

static int interrupts = 0;

__declspec(dllexport) int Py_IsInitialized(void) { return 1; }
__declspec(dllexport) void PyErr_SetInterrupt(void) { interrupts++; }
__declspec(dllexport) int standin_interrupts(void) { return interrupts; }
