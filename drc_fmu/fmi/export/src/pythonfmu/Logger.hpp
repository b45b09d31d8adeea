// pythonfmu 0.7.0 src/pythonfmu/Logger.hpp, patched for drc-cosim: messages with status fmi2Warning or
// worse reach the importer's logger even when loggingOn is false (as the FMI Reference FMUs do): the
// reason for a refused value or step is then on the terminal of `fmpy simulate` without
// --debug-logging. fmi2OK messages (information) stay behind loggingOn and the categories.
#ifndef PYTHONFMU_LOGGER_HPP
#define PYTHONFMU_LOGGER_HPP

#include "fmi/fmi2Functions.h"

#include <algorithm>
#include <string>
#include <vector>

namespace pythonfmu
{

class PyLogger
{

public:
    explicit PyLogger(std::string instanceName)
        : instanceName_(std::move(instanceName))
    { }

    void setDebugLogging(bool flag, const std::vector<std::string>& categories = {})
    {
        debugLogging_ = flag;
        categories_ = categories;
    }

    // Logs a message.
    void log(fmi2Status s, const std::string& message)
    {
        log(s, "", message);
    }

    void log(fmi2Status s, const std::string& category, const std::string& message)
    {
        if (s != fmi2OK && s != fmi2Pending) {
            debugLog(s, category, message);
        } else if (debugLogging_) {
            if (categories_.empty() || std::find(categories_.begin(), categories_.end(), category) != categories_.end()) {
                debugLog(s, category, message);
            }
        }
    }

    virtual ~PyLogger() = default;

private:
    bool debugLogging_{false};

protected:
    std::string instanceName_;
    std::vector<std::string> categories_;

    virtual void debugLog(fmi2Status s, const std::string& category, const std::string& message) = 0;
};

} // namespace pythonfmu

#endif // PYTHONFMU_LOGGER_HPP
