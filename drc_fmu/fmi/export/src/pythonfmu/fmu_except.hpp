// pythonfmu 0.7.0 src/pythonfmu/fmu_except.hpp, patched for drc-cosim: status_error carries the FMI
// status a Python exception asked for (attribute `fmi2_status`), so that e.g. a rejected value given to
// fmi2SetReal is answered with fmi2Error (the instance can be reset) instead of fmi2Fatal.
#ifndef PYTHONFMU_FMU_EXCEPT_HPP
#define PYTHONFMU_FMU_EXCEPT_HPP

#include "fmi/fmi2Functions.h"

#include <stdexcept>
#include <string>

namespace pythonfmu {

    class fatal_error final : public std::runtime_error {
    public:
        explicit fatal_error(const std::string &msg) : std::runtime_error(msg) {}
    };

    // A Python exception with an integer attribute fmi2_status in {fmi2Warning, fmi2Discard, fmi2Error}.
    class status_error final : public std::runtime_error {
    public:
        status_error(fmi2Status status, const std::string &msg) : std::runtime_error(msg), status(status) {}
        fmi2Status status;
    };

}// namespace pythonfmu

#endif//PYTHONFMU_FMU_EXCEPT_HPP
