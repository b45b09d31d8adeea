// pythonfmu 0.7.0 src/pythonfmu/PySlaveInstance.cpp, patched for drc-cosim (MIT licence, see ../../LICENSE).
//
// What changed against 0.7.0 and why (measured in docs/third-party.md, "Why the plant FMU ships its own
// pythonfmu export library"):
// * findClass no longer re-executes the FMU script's source in the module's namespace on every
//   fmi2Instantiate. 0.7.0 did, ignored an exception raised by that second execution and then called
//   Py_DECREF on the NULL that the next C-API call returned with the exception pending: a segfault in
//   fmi2Instantiate whenever the script's import-time code cannot run twice, e.g. the second
//   fmpy.simulate_fmu("X.fmu") (the module is cached from the first, deleted unzip folder, and a data file
//   next to it is gone). It also released a borrowed reference (the module's __dict__) and leaked the
//   MRO list. Now the module is imported (once per process, like any Python module) and the class is
//   looked up in it: the class whose MRO holds pythonfmu's Fmi2Slave deepest, as before.
// * An exception is fetched before anything else touches the C API, the FMU's queued log messages are
//   delivered, and the instance is NOT torn down (0.7.0 released pInstance_/pClass_ there and released
//   them again in fmi2FreeInstance: a double free after any fmi2Fatal). An exception carrying an
//   integer attribute `fmi2_status` (1 warning, 2 discard, 3 error) is answered with that status.
// * The interpreter is started by ensurePython() (PyState.hpp) and never finalized; no static object
//   with a destructor is left (0.7.0's static shared_ptr was used after its destruction at exit).
// * Smaller leaks fixed: the sys.path entry (now added once per folder), the fmi2SetFMUstate result.

#include "fmu_except.hpp"

#include "pythonfmu/Logger.hpp"
#include "pythonfmu/PyState.hpp"
#include "pythonfmu/SlaveInstance.hpp"

#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <utility>

using namespace pythonfmu;

namespace
{
std::string getline(const std::filesystem::path& fileName)
{
    std::string line;
    std::ifstream infile(fileName);
    std::getline(infile, line);
    return line;
}

// New reference to the model class of module `moduleName`, or nullptr with a Python exception set.
PyObject* findClass(const std::string& moduleName)
{
    PyObject* module = PyImport_ImportModule(moduleName.c_str());
    if (module == nullptr) return nullptr;
    PyObject* slaveModule = PyImport_ImportModule("pythonfmu.fmi2slave");
    if (slaveModule == nullptr) {
        Py_DECREF(module);
        return nullptr;
    }
    PyObject* base = PyObject_GetAttrString(slaveModule, "Fmi2Slave");
    Py_DECREF(slaveModule);
    if (base == nullptr) {
        Py_DECREF(module);
        return nullptr;
    }

    PyObject* found = nullptr; // borrowed from the module's dict
    Py_ssize_t deepest = 0;
    PyObject* namespace_ = PyModule_GetDict(module); // borrowed
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    while (PyDict_Next(namespace_, &pos, &key, &value)) {
        if (!PyType_Check(value) || value == base) continue;
        const int sub = PyObject_IsSubclass(value, base);
        if (sub != 1) {
            if (sub < 0) PyErr_Clear();
            continue;
        }
        PyObject* mro = PyObject_GetAttrString(value, "__mro__");
        if (mro == nullptr) {
            PyErr_Clear();
            continue;
        }
        const Py_ssize_t depth = PySequence_Index(mro, base);
        Py_DECREF(mro);
        if (depth < 0) {
            PyErr_Clear();
            continue;
        }
        if (depth > deepest) {
            deepest = depth;
            found = value;
        }
    }
    Py_DECREF(base);
    if (found == nullptr) {
        PyErr_Format(PyExc_TypeError, "module %s defines no subclass of pythonfmu.Fmi2Slave", moduleName.c_str());
        Py_DECREF(module);
        return nullptr;
    }
    Py_INCREF(found);
    Py_DECREF(module);
    return found;
}

void py_safe_run(const std::function<void(PyGILState_STATE gilState)>& f)
{
    PyGILState_STATE gil_state = PyGILState_Ensure();
    f(gil_state);
    PyGILState_Release(gil_state);
}

// str(obj) as UTF-8, "" when that fails (clears the error).
std::string text(PyObject* obj)
{
    std::string out;
    if (obj == nullptr) return out;
    PyObject* s = PyObject_Str(obj);
    if (s != nullptr) {
        PyObject* b = PyUnicode_AsEncodedString(s, "utf-8", "replace");
        if (b != nullptr) {
            out = PyBytes_AsString(b);
            Py_DECREF(b);
        }
        Py_DECREF(s);
    }
    if (out.empty()) PyErr_Clear();
    return out;
}

} // namespace

class PySlaveInstance : public SlaveInstance
{
public:
    explicit PySlaveInstance(fmu_data data)
        : data_(std::move(data))
    {
        py_safe_run([this](PyGILState_STATE gilState) {
            // Put the resources folder first on sys.path (once: a process may create many instances)
            PyObject* sys_module = PyImport_ImportModule("sys");
            if (sys_module == nullptr) {
                handle_py_exception("[ctor] PyImport_ImportModule", gilState);
            }
            PyObject* sys_path = PyObject_GetAttrString(sys_module, "path");
            Py_DECREF(sys_module);
            if (sys_path == nullptr) {
                handle_py_exception("[ctor] PyObject_GetAttrString", gilState);
            }
            PyObject* folder = PyUnicode_FromString(resourceLocation().c_str());
            int success = folder == nullptr ? -1 : 0;
            if (success == 0 && PySequence_Contains(sys_path, folder) != 1) {
                success = PyList_Insert(sys_path, 0, folder);
            }
            Py_XDECREF(folder);
            Py_DECREF(sys_path);
            if (success != 0) {
                handle_py_exception("[ctor] PyList_Insert", gilState);
            }

            std::string moduleName = getline(resourceLocation() + "/slavemodule.txt");

            pClass_ = findClass(moduleName);
            if (pClass_ == nullptr) {
                handle_py_exception("[ctor] findClass", gilState);
            }

            initialize(gilState);
        });
    }

    void clearLogBuffer() const
    {
        clearLogStrBuffer();

        PyObject* msgField = Py_BuildValue("s", "msg");
        PyObject* categoryField = Py_BuildValue("s", "category");
        PyObject* statusField = Py_BuildValue("s", "status");

        if (pMessages_ != nullptr && PyList_Check(pMessages_)) {
            const auto size = PyList_Size(pMessages_);
            for (auto i = 0; i < size; i++) {
                PyObject* msg = PyList_GetItem(pMessages_, i);

                const auto msgAttr = PyObject_GetAttr(msg, msgField);
                const auto categoryAttr = PyObject_GetAttr(msg, categoryField);
                const auto statusAttr = PyObject_GetAttr(msg, statusField);

                const auto statusValue = static_cast<fmi2Status>(PyLong_AsLong(statusAttr));

                PyObject* msgValue = PyUnicode_AsEncodedString(msgAttr, "utf-8", nullptr);
                char* msgStr = PyBytes_AsString(msgValue);
                logStrBuffer.emplace_back(msgValue);

                const char* categoryStr = "";
                if (categoryAttr != Py_None) {
                    PyObject* categoryValue = PyUnicode_AsEncodedString(categoryAttr, "utf-8", nullptr);
                    categoryStr = PyBytes_AsString(categoryValue);
                    logStrBuffer.emplace_back(categoryValue);
                }
                Py_XDECREF(msgAttr);
                Py_XDECREF(categoryAttr);
                Py_XDECREF(statusAttr);

                log(statusValue, categoryStr, msgStr);
            }
            PyList_SetSlice(pMessages_, 0, size, nullptr);
        }

        Py_DECREF(msgField);
        Py_DECREF(categoryField);
        Py_DECREF(statusField);
    }

    void initialize(PyGILState_STATE gilState)
    {
        Py_XDECREF(pInstance_);
        Py_XDECREF(pMessages_);
        pInstance_ = nullptr;
        pMessages_ = nullptr;

        PyObject* args = PyTuple_New(0);
        PyObject* kwargs = Py_BuildValue("{ss,ss,sn,si}",
            "instance_name", data_.instanceName.c_str(),
            "resources", data_.resourceLocation.c_str(),
            "logger", data_.fmiLogger,
            "visible", data_.visible);
        pInstance_ = PyObject_Call(pClass_, args, kwargs);
        Py_DECREF(args);
        Py_DECREF(kwargs);
        if (pInstance_ == nullptr) {
            handle_py_exception("[initialize] PyObject_Call", gilState);
        }
        pMessages_ = PyObject_CallMethod(pInstance_, "_get_log_queue", nullptr);
        if (pMessages_ == nullptr) {
            handle_py_exception("[initialize] _get_log_queue", gilState);
        }
    }

    void SetupExperiment(double startTime, std::optional<double> stop, std::optional<double> tolerance) override
    {
        py_safe_run([this, startTime, stop, tolerance](PyGILState_STATE gilState) {
            PyObject* pyStop = stop ? Py_BuildValue("d", *stop) : (Py_INCREF(Py_None), Py_None);
            PyObject* pyTol = tolerance ? Py_BuildValue("d", *tolerance) : (Py_INCREF(Py_None), Py_None);

            auto f = PyObject_CallMethod(pInstance_, "setup_experiment", "(dOO)", startTime, pyStop, pyTol);

            Py_DECREF(pyStop);
            Py_DECREF(pyTol);

            if (f == nullptr) {
                handle_py_exception("[setupExperiment] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    void EnterInitializationMode() override
    {
        call0("enter_initialization_mode", "[enterInitializationMode] PyObject_CallMethod");
    }

    void ExitInitializationMode() override
    {
        call0("exit_initialization_mode", "[exitInitializationMode] PyObject_CallMethod");
    }

    bool Step(double currentTime, double stepSize) override
    {
        bool status;
        py_safe_run([this, &status, currentTime, stepSize](PyGILState_STATE gilState) {
            auto f = PyObject_CallMethod(pInstance_, "do_step", "(dd)", currentTime, stepSize);
            if (f == nullptr) {
                handle_py_exception("[doStep] PyObject_CallMethod", gilState);
            }
            status = static_cast<bool>(PyObject_IsTrue(f));
            Py_DECREF(f);
            clearLogBuffer();
        });

        return status;
    }

    void Reset() override
    {
        py_safe_run([this](PyGILState_STATE gilState) {
            initialize(gilState);
        });
    }

    void Terminate() override
    {
        call0("terminate", "[terminate] PyObject_CallMethod");
    }

    void SetReal(const fmi2ValueReference* vr, std::size_t nvr, const fmi2Real* values) override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* vrs = PyList_New(nvr);
            PyObject* refs = PyList_New(nvr);
            for (std::size_t i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("I", vr[i]));
                PyList_SetItem(refs, i, Py_BuildValue("d", values[i]));
            }
            setter("set_real", "[setReal] PyObject_CallMethod", vrs, refs, gilState);
        });
    }

    void SetInteger(const fmi2ValueReference* vr, std::size_t nvr, const fmi2Integer* values) override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* vrs = PyList_New(nvr);
            PyObject* refs = PyList_New(nvr);
            for (std::size_t i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("I", vr[i]));
                PyList_SetItem(refs, i, Py_BuildValue("i", values[i]));
            }
            setter("set_integer", "[setInteger] PyObject_CallMethod", vrs, refs, gilState);
        });
    }

    void SetBoolean(const fmi2ValueReference* vr, std::size_t nvr, const fmi2Boolean* values) override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* vrs = PyList_New(nvr);
            PyObject* refs = PyList_New(nvr);
            for (std::size_t i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("I", vr[i]));
                PyList_SetItem(refs, i, PyBool_FromLong(values[i]));
            }
            setter("set_boolean", "[setBoolean] PyObject_CallMethod", vrs, refs, gilState);
        });
    }

    void SetString(const fmi2ValueReference* vr, std::size_t nvr, fmi2String const* values) override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* vrs = PyList_New(nvr);
            PyObject* refs = PyList_New(nvr);
            for (std::size_t i = 0; i < nvr; i++) {
                PyList_SetItem(vrs, i, Py_BuildValue("I", vr[i]));
                PyList_SetItem(refs, i, Py_BuildValue("s", values[i]));
            }
            setter("set_string", "[setString] PyObject_CallMethod", vrs, refs, gilState);
        });
    }

    void GetReal(const fmi2ValueReference* vr, std::size_t nvr, fmi2Real* values) const override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* refs = getter("get_real", "[getReal] PyObject_CallMethod", vr, nvr, gilState);
            for (std::size_t i = 0; i < nvr; i++) {
                values[i] = PyFloat_AsDouble(PyList_GetItem(refs, i));
            }
            Py_DECREF(refs);
            clearLogBuffer();
        });
    }

    void GetInteger(const fmi2ValueReference* vr, std::size_t nvr, fmi2Integer* values) const override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* refs = getter("get_integer", "[getInteger] PyObject_CallMethod", vr, nvr, gilState);
            for (std::size_t i = 0; i < nvr; i++) {
                values[i] = static_cast<fmi2Integer>(PyLong_AsLong(PyList_GetItem(refs, i)));
            }
            Py_DECREF(refs);
            clearLogBuffer();
        });
    }

    void GetBoolean(const fmi2ValueReference* vr, std::size_t nvr, fmi2Boolean* values) const override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            PyObject* refs = getter("get_boolean", "[getBoolean] PyObject_CallMethod", vr, nvr, gilState);
            for (std::size_t i = 0; i < nvr; i++) {
                values[i] = PyObject_IsTrue(PyList_GetItem(refs, i));
            }
            Py_DECREF(refs);
            clearLogBuffer();
        });
    }

    void GetString(const fmi2ValueReference* vr, std::size_t nvr, fmi2String* values) const override
    {
        py_safe_run([this, &vr, nvr, &values](PyGILState_STATE gilState) {
            clearStrBuffer();
            PyObject* refs = getter("get_string", "[getString] PyObject_CallMethod", vr, nvr, gilState);
            for (std::size_t i = 0; i < nvr; i++) {
                PyObject* value = PyUnicode_AsEncodedString(PyList_GetItem(refs, i), "utf-8", nullptr);
                values[i] = PyBytes_AsString(value);
                strBuffer.emplace_back(value);
            }
            Py_DECREF(refs);
            clearLogBuffer();
        });
    }

    void GetFMUstate(fmi2FMUstate& state) override
    {
        py_safe_run([this, &state](PyGILState_STATE gilState) {
            auto f = PyObject_CallMethod(pInstance_, "_get_fmu_state", nullptr);
            if (f == nullptr) {
                handle_py_exception("[_get_fmu_state] PyObject_CallMethod", gilState);
            }
            state = reinterpret_cast<fmi2FMUstate*>(f);
            clearLogBuffer();
        });
    }

    void SetFMUstate(const fmi2FMUstate& state) override
    {
        py_safe_run([this, &state](PyGILState_STATE gilState) {
            auto pyState = reinterpret_cast<PyObject*>(state);
            auto f = PyObject_CallMethod(pInstance_, "_set_fmu_state", "(O)", pyState);
            if (f == nullptr) {
                handle_py_exception("[_set_fmu_state] PyObject_CallMethod", gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    void FreeFMUstate(fmi2FMUstate& state) override
    {
        py_safe_run([&state](PyGILState_STATE) {
            auto f = reinterpret_cast<PyObject*>(state);
            Py_XDECREF(f);
        });
    }

    size_t SerializedFMUstateSize(const fmi2FMUstate& state) override
    {
        size_t size;
        py_safe_run([this, &state, &size](PyGILState_STATE gilState) {
            auto pyState = reinterpret_cast<PyObject*>(state);
            PyObject* pyStateBytes = PyObject_CallMethod(pClass_, "_fmu_state_to_bytes", "(O)", pyState);
            if (pyStateBytes == nullptr) {
                handle_py_exception("[SerializedFMUstateSize] PyObject_CallMethod", gilState);
            }
            size = PyBytes_Size(pyStateBytes);
            Py_DECREF(pyStateBytes);
            clearLogBuffer();
        });
        return size;
    }

    void SerializeFMUstate(const fmi2FMUstate& state, fmi2Byte* bytes, size_t size) override
    {
        py_safe_run([this, &state, &bytes, size](PyGILState_STATE gilState) {
            auto pyState = reinterpret_cast<PyObject*>(state);
            PyObject* pyStateBytes = PyObject_CallMethod(pClass_, "_fmu_state_to_bytes", "(O)", pyState);
            if (pyStateBytes == nullptr) {
                handle_py_exception("[SerializeFMUstate] PyObject_CallMethod", gilState);
            }
            char* c = PyBytes_AsString(pyStateBytes);
            if (c == nullptr) {
                handle_py_exception("[SerializeFMUstate] PyBytes_AsString", gilState);
            }
            for (size_t i = 0; i < size; i++) {
                bytes[i] = c[i];
            }
            Py_DECREF(pyStateBytes);
            clearLogBuffer();
        });
    }

    void DeSerializeFMUstate(const fmi2Byte bytes[], size_t size, fmi2FMUstate& state) override
    {
        py_safe_run([this, &bytes, size, &state](PyGILState_STATE gilState) {
            PyObject* pyStateBytes = PyBytes_FromStringAndSize(bytes, size);
            if (pyStateBytes == nullptr) {
                handle_py_exception("[DeSerializeFMUstate] PyBytes_FromStringAndSize", gilState);
            }
            PyObject* pyState = PyObject_CallMethod(pClass_, "_fmu_state_from_bytes", "(O)", pyStateBytes);
            Py_DECREF(pyStateBytes);
            if (pyState == nullptr) {
                handle_py_exception("[DeSerializeFMUstate] PyObject_CallMethod", gilState);
            }
            state = reinterpret_cast<fmi2FMUstate*>(pyState);
            clearLogBuffer();
        });
    }

    ~PySlaveInstance() override
    {
        py_safe_run([this](PyGILState_STATE) {
            cleanPyObject();
        });
    }

private:
    fmu_data data_;

    PyObject* pClass_{};
    PyObject* pInstance_{};
    PyObject* pMessages_{};

    mutable std::vector<PyObject*> strBuffer;
    mutable std::vector<PyObject*> logStrBuffer;

    std::string resourceLocation() const
    {
        return data_.resourceLocation;
    }

    void log(fmi2Status s, const std::string& category, const std::string& message) const
    {
        data_.fmiLogger->log(s, category, message);
    }

    void call0(const char* method, const char* what)
    {
        py_safe_run([this, method, what](PyGILState_STATE gilState) {
            auto f = PyObject_CallMethod(pInstance_, method, nullptr);
            if (f == nullptr) {
                handle_py_exception(what, gilState);
            }
            Py_DECREF(f);
            clearLogBuffer();
        });
    }

    // Calls method(vrs, values), consuming both lists.
    void setter(const char* method, const char* what, PyObject* vrs, PyObject* values, PyGILState_STATE gilState)
    {
        auto f = PyObject_CallMethod(pInstance_, method, "(OO)", vrs, values);
        Py_DECREF(vrs);
        Py_DECREF(values);
        if (f == nullptr) {
            handle_py_exception(what, gilState);
        }
        Py_DECREF(f);
        clearLogBuffer();
    }

    // New reference to the list method(vrs) returned.
    PyObject* getter(const char* method, const char* what, const fmi2ValueReference* vr, std::size_t nvr,
        PyGILState_STATE gilState) const
    {
        PyObject* vrs = PyList_New(nvr);
        for (std::size_t i = 0; i < nvr; i++) {
            PyList_SetItem(vrs, i, Py_BuildValue("I", vr[i]));
        }
        auto refs = PyObject_CallMethod(pInstance_, method, "(O)", vrs);
        Py_DECREF(vrs);
        if (refs == nullptr) {
            handle_py_exception(what, gilState);
        }
        return refs;
    }

    void clearStrBuffer() const
    {
        for (auto obj : strBuffer) {
            Py_DECREF(obj);
        }
        strBuffer.clear();
    }

    void clearLogStrBuffer() const
    {
        for (auto obj : logStrBuffer) {
            Py_DECREF(obj);
        }
        logStrBuffer.clear();
    }

    void cleanPyObject()
    {
        clearLogBuffer();
        clearLogStrBuffer();
        clearStrBuffer();
        Py_XDECREF(pClass_);
        Py_XDECREF(pInstance_);
        Py_XDECREF(pMessages_);
        pClass_ = pInstance_ = pMessages_ = nullptr;
    }

    // Turn the pending Python exception into a C++ exception (fmi2.cpp maps it to the FMI status);
    // releases the GIL, since the exception leaves py_safe_run before it could.
    [[noreturn]] void handle_py_exception(const std::string& what, PyGILState_STATE gilState) const
    {
        PyObject *pExcType, *pExcValue, *pExcTraceback;
        PyErr_Fetch(&pExcType, &pExcValue, &pExcTraceback); // first: no C-API call with an error pending
        PyErr_NormalizeException(&pExcType, &pExcValue, &pExcTraceback);

        long status = 0;
        std::string message;
        if (pExcValue != nullptr) {
            PyObject* requested = PyObject_GetAttrString(pExcValue, "fmi2_status");
            if (requested != nullptr && PyLong_Check(requested)) status = PyLong_AsLong(requested);
            Py_XDECREF(requested);
            PyErr_Clear();
            message = text(pExcValue);
            if (status < fmi2Warning || status > fmi2Error) {
                PyObject* name = pExcType != nullptr ? PyObject_GetAttrString(pExcType, "__name__") : nullptr;
                message = "Fatal py exception encountered: " + what + "\n" + text(name) + ": " + message;
                Py_XDECREF(name);
                PyErr_Clear();
                status = 0;
            }
        } else {
            message = "Fatal py exception encountered: " + what + "\nunknown error";
        }
        Py_XDECREF(pExcType);
        Py_XDECREF(pExcValue);
        Py_XDECREF(pExcTraceback);

        clearLogBuffer(); // what the FMU logged before it raised comes before the error itself
        PyErr_Clear();
        PyGILState_Release(gilState);

        if (status != 0) throw status_error(static_cast<fmi2Status>(status), message);
        throw fatal_error(message);
    }
};

std::unique_ptr<SlaveInstance> pythonfmu::createInstance(fmu_data data)
{
    ensurePython();
    return std::make_unique<PySlaveInstance>(std::move(data));
}
