/* bridge_model.c - the interpreter, finding and creating the model class, the resource location. */
#include "bridge.h"

const char *const METHOD_NAMES[N_METHODS] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step", "terminate",
    "_get_log_queue", "get_real", "get_integer", "get_boolean", "get_string",
    "set_real", "set_integer", "set_boolean", "set_string",
    "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes", "_fmu_state_from_bytes",
};

/* ---------------------------------------------------------------- the Python side of the loader */

/* Name under which the helper below lives in sys.modules (shared by every FMU built with this
 * bridge in one process; change the version when the helper's functions change). */
#define HELPER_NAME "_fmi2_bridge_helper_v2"

/* Finding the model class and describing an exception are clearer in Python than in C. */
static const char HELPER_SOURCE[] =
    "import _thread, os, sys, traceback\n"
    "\n"
    "# host threads may instantiate at once: one of them imports, the others wait for the whole module\n"
    "_lock = _thread.RLock()\n"
    "\n"
    "def _is_slave(c):\n"
    "    # by name, not identity: the FMU's resources and the host may each bring a copy of pythonfmu\n"
    "    return isinstance(c, type) and any(b.__name__ == 'Fmi2Slave' and b.__module__ == 'pythonfmu.fmi2slave'\n"
    "                                       for b in c.__mro__[1:])\n"
    "\n"
    "def model_class(resources, identifier):\n"
    "    with _lock:\n"
    "        return _model_class(resources, identifier)\n"
    "\n"
    "def _model_class(resources, identifier):\n"
    "    with open(os.path.join(resources, 'slavemodule.txt'), encoding='utf-8') as f:\n"
    "        module_name = f.readline().strip()\n"
    "    script = os.path.join(resources, module_name + '.py')\n"
    "    if not module_name or not os.path.isfile(script):\n"
    "        raise ImportError(f'{resources}/slavemodule.txt names the module {module_name!r}, '\n"
    "                          f'but there is no {script}')\n"
    "    # one module per folder: a new unzip folder gets a fresh import, the same folder its module\n"
    "    name = '%s__fmu_%x' % (module_name, hash(resources) & 0xFFFFFFFFFFFF)\n"
    "    module = sys.modules.get(name)\n"
    "    if module is None or getattr(module, '__file__', None) != script:\n"
    "        if resources not in sys.path:\n"
    "            sys.path.insert(0, resources)   # the script's own imports (its package, pythonfmu)\n"
    "        import importlib.util\n"
    "        spec = importlib.util.spec_from_file_location(name, script)\n"
    "        module = importlib.util.module_from_spec(spec)\n"
    "        sys.modules[name] = module          # pickle finds the script's classes by module name\n"
    "        try:\n"
    "            spec.loader.exec_module(module)\n"
    "        except BaseException:\n"
    "            del sys.modules[name]\n"
    "            raise\n"
    "    found = getattr(module, identifier, None)  # pythonfmu: model identifier = class name\n"
    "    if _is_slave(found):\n"
    "        return found\n"
    "    classes = [c for c in vars(module).values() if _is_slave(c)]\n"
    "    own = [c for c in classes if c.__module__ == name] or classes\n"
    "    if not own:\n"
    "        raise TypeError(f'{script} defines no subclass of pythonfmu.Fmi2Slave')\n"
    "    return max(own, key=lambda c: len(c.__mro__))  # the most derived: not an imported base\n"
    "\n"
    "def failure(exc, where):\n"
    "    '''(status, message, traceback text, deliberate) of an exception raised by the model.'''\n"
    "    trace = ''.join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip()\n"
    "    status = getattr(exc, 'fmi2_status', None)\n"
    "    if isinstance(status, int) and 1 <= status <= 4:\n"
    "        return int(status), str(exc), trace, True\n"
    "    return 3, f'{where}: {type(exc).__name__}: {exc}', trace, False\n";

/* ---------------------------------------------------------------- the interpreter */

static pthread_once_t interpreter_once = PTHREAD_ONCE_INIT;

static void start_interpreter(void)
{
    if (Py_IsInitialized()) return; /* a Python host: its interpreter, never ours to finalize */
#ifdef BRIDGE_LIBPYTHON
    /* The auxiliary dependency loaded libpython into this library's local scope only; extension
     * modules (math, numpy) look the C API up in the global scope: promote it before they load. */
    if (dlopen(BRIDGE_LIBPYTHON, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL) == NULL) (void)dlerror();
#endif
    Py_InitializeEx(0);
    (void)PyEval_SaveThread(); /* release the GIL: every call takes it with PyGILState_Ensure */
}

void start_python(void) { pthread_once(&interpreter_once, start_interpreter); }

/* ---------------------------------------------------------------- creating the model */

static PyObject *helper_module(void)
{
    PyObject *modules = PyImport_GetModuleDict(); /* borrowed */
    PyObject *module = PyDict_GetItemString(modules, HELPER_NAME), *code, *result;
    if (module) {
        Py_INCREF(module);
        return module;
    }
    code = Py_CompileString(HELPER_SOURCE, "<" HELPER_NAME ">", Py_file_input);
    if (!code) return NULL;
    module = PyModule_New(HELPER_NAME);
    if (module && PyDict_SetItemString(PyModule_GetDict(module), "__builtins__", PyEval_GetBuiltins()) == 0 &&
        (result = PyEval_EvalCode(code, PyModule_GetDict(module), PyModule_GetDict(module))) != NULL) {
        Py_DECREF(result);
        /* another thread may have made one while this one ran Python code: the first registered
         * wins (no Python code runs between the look-up and the store, so no thread switch) */
        result = PyDict_GetItemString(modules, HELPER_NAME);
        if (result) {
            Py_INCREF(result);
            Py_DECREF(module);
            Py_DECREF(code);
            return result;
        }
        if (PyDict_SetItemString(modules, HELPER_NAME, module) == 0) {
            Py_DECREF(code);
            return module;
        }
    }
    Py_DECREF(code);
    Py_XDECREF(module);
    return NULL;
}

/* pythonfmu names the binary after the model identifier, which is the class name. */
static char *model_identifier(void)
{
    Dl_info info;
    const char *file, *slash;
    char *name, *dot;
    if (!dladdr((void *)&fmi2Instantiate, &info) || !info.dli_fname) return strdup("");
    file = info.dli_fname;
    slash = strrchr(file, '/');
    name = strdup(slash ? slash + 1 : file);
    if (name && (dot = strrchr(name, '.')) != NULL) *dot = '\0';
    return name;
}

/* Method names, the helper, the model class. 0 with a Python exception set. */
int bind_model(Bridge *b)
{
    PyObject *helper, *identifier, *folder;
    char *id;
    int m;
    for (m = 0; m < N_METHODS; m++)
        if (!(b->method[m] = PyUnicode_InternFromString(METHOD_NAMES[m]))) return 0;
    if (!(helper = helper_module())) return 0;
    b->failure = PyObject_GetAttrString(helper, "failure");
    id = model_identifier();
    identifier = id ? PyUnicode_FromString(id) : NULL;
    free(id);
    folder = PyUnicode_DecodeFSDefault(b->resources); /* a path: any bytes, as the OS gives them */
    if (b->failure && identifier && folder)
        b->cls = PyObject_CallMethod(helper, "model_class", "OO", folder, identifier);
    Py_XDECREF(identifier);
    Py_XDECREF(folder);
    Py_DECREF(helper);
    return b->cls != NULL;
}

/* A new instance of the class (fmi2Instantiate, fmi2Reset); the old one is dropped on success. */
int make_slave(Bridge *b)
{
    PyObject *args = PyTuple_New(0), *folder = PyUnicode_DecodeFSDefault(b->resources);
    PyObject *kwargs = NULL, *slave = NULL, *queue = NULL;
    /* the keywords pythonfmu's Fmi2Slave.__init__ reads */
    kwargs = args && folder ? Py_BuildValue("{s:s,s:O,s:O}", "instance_name", b->name, "resources", folder,
                                            "visible", b->visible ? Py_True : Py_False)
                            : NULL;
    Py_XDECREF(folder);
    if (kwargs) slave = PyObject_Call(b->cls, args, kwargs);
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    if (slave) queue = PyObject_CallMethodObjArgs(slave, b->method[M_LOG_QUEUE], NULL);
    if (queue && !PyList_Check(queue)) {
        PyErr_SetString(PyExc_TypeError, "_get_log_queue() must return a list");
        Py_CLEAR(queue);
    }
    if (!queue) {
        Py_XDECREF(slave);
        return 0;
    }
    replace(&b->slave, slave);
    replace(&b->queue, queue);
    return 1;
}

void release_python(Bridge *b)
{
    int m;
    for (m = 0; m < N_METHODS; m++) Py_CLEAR(b->method[m]);
    Py_CLEAR(b->queue);
    Py_CLEAR(b->slave);
    Py_CLEAR(b->cls);
    Py_CLEAR(b->failure);
    Py_CLEAR(b->strings);
}

void release_c(Bridge *b)
{
    size_t i;
    for (i = 0; i < b->n_categories; i++) free(b->categories[i]);
    free(b->categories);
    free(b->name);
    free(b->resources);
    b->magic = 0;
    free(b);
}

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* The folder of a resource location: file:///p, file:/p, file://localhost/p or a plain path,
 * percent-decoded, without a trailing slash. NULL for another host in the URI or no memory. */
char *resources_path(const char *uri)
{
    const char *p = uri;
    char *path, *q;
    size_t len;
    if (!strncmp(p, "file:", 5)) {
        p += 5;
        if (!strncmp(p, "//localhost/", 12)) p += 11;
        else if (!strncmp(p, "///", 3)) p += 2;
        else if (!strncmp(p, "//", 2)) return NULL;
    }
    path = malloc(strlen(p) + 1);
    if (!path) return NULL;
    for (q = path; *p; p++) {
        if (*p == '%' && hex_digit(p[1]) >= 0 && hex_digit(p[2]) >= 0) {
            *q++ = (char)(hex_digit(p[1]) * 16 + hex_digit(p[2]));
            p += 2;
        } else {
            *q++ = *p;
        }
    }
    *q = '\0';
    len = strlen(path);
    while (len > 1 && path[len - 1] == '/') path[--len] = '\0';
    return path;
}

