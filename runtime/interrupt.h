#pragma once
// What an interrupted process leaves behind: nothing. Outputs are written under a temporary
// name and renamed; while such a file exists it is registered here, and on SIGINT or SIGTERM the
// handler removes every registered file and ends the process at once with 128 + the signal
// (130, 143). Under mpirun a rank that ends so makes the launcher end the others, whose own
// handlers then remove their files too.
//
// Thread-safety: register/unregister from any thread; the handler uses only async-signal-safe
// calls (unlink, write, nanosleep, _exit) on a fixed table, so it may run on any thread at any
// time.

#include <string>

namespace tessera::runtime {

// Installs the SIGINT and SIGTERM handlers (once; later calls do nothing), and ignores SIGXFSZ:
// a file past the process's file size limit (`ulimit -f`, a batch system's) is then an error
// naming the file (EFBIG), not a kill without a message.
void install_interrupt_handlers();

// Registers `path` (a temporary file this process is about to create) for removal on
// interruption, until unregister_temp_file(path). Call it before creating the file and
// temp_file_created(path) once the creation returned (made or failed): a handler that runs
// meanwhile, on another thread, waits for it and then removes the file (and if it gave up
// waiting, temp_file_created removes the file itself). If a handler is already ending the
// process, neither returns. At most 64 at a time and 4095 bytes a path; beyond
// that a path is not registered (and would be left behind).
void register_temp_file(const std::string& path);
void temp_file_created(const std::string& path);
void unregister_temp_file(const std::string& path);

// RAII registration for the life of a temporary file.
class TempFileGuard {
  public:
    explicit TempFileGuard(std::string path) : path_(std::move(path)) {
        register_temp_file(path_);
        temp_file_created(path_);
    }
    ~TempFileGuard() { unregister_temp_file(path_); }
    TempFileGuard(const TempFileGuard&) = delete;
    TempFileGuard& operator=(const TempFileGuard&) = delete;

  private:
    std::string path_;
};

}  // namespace tessera::runtime
