#pragma once
// Temporary files for outputs that must never be seen half-written. By default a file is made
// without a name (O_TMPFILE) in its final directory and given a name only when complete: no
// signal, not even SIGKILL, can leave a half-written file or a temporary behind. Where the file
// system has no O_TMPFILE, or for a writer that must reopen the file by its name (an image
// library: Naming::Named), it is written under an unpredictable temporary name next to its final
// one and renamed over it when complete. Such a name is registered for removal on SIGINT and
// SIGTERM (runtime/interrupt.h) before the file exists, so no catchable signal can leave it
// behind, and it is created exclusively, so an existing file or a planted symbolic link of that
// name is never opened or truncated by the creation. Write through fd() (write_all).
// TESSERA_NAMED_TEMP_FILES=1 in the environment makes every file Named (the tests of the signal
// handlers' removal use it).

#include <cstddef>
#include <string>

namespace tessera::runtime {

class TempFile {
  public:
    enum class Naming {
        Unnamed,  // O_TMPFILE where the file system has it, else Named
        Named,  // always a name: for writers that reopen the file by path()
    };
    // Unnamed: an O_TMPFILE file in final_path's directory (where /proc is mounted: commit()
    // links through /proc/self/fd); path() is then only a description for messages. Named (or no
    // O_TMPFILE): creates "<final_path without extension>.tmp.<pid>. <16 random hex
    // digits><extension>" (`extension` is kept last for writers that pick the format by it, e.g.
    // ".png"; "" for none) with O_CREAT | O_EXCL | O_NOFOLLOW, retrying another name on a clash.
    // Mode 0666 less the umask either way. Throws std::system_error naming the path if it cannot be
    // created.
    explicit TempFile(const std::string& final_path, const std::string& extension = "",
                      Naming naming = Naming::Unnamed);
    // Closes the descriptor; removes the file unless commit() renamed it.
    ~TempFile();
    TempFile(const TempFile&) = delete;
    TempFile& operator=(const TempFile&) = delete;

    // The temporary name (or, unnamed, "<final_path> (unnamed temporary file)").
    const std::string& path() const { return path_; }
    // False while the file has no name (O_TMPFILE).
    bool named() const { return !unnamed_; }
    // The open descriptor (write-only), or -1 after close().
    int fd() const { return fd_; }
    // Writes all of `text` at the current offset. Throws std::system_error naming the path.
    void write_all(const void* data, std::size_t size);
    // Closes the descriptor (writers that reopen a Named file by its name call it first; an
    // unnamed file would be gone, so that is a logic error). Throws std::system_error naming the
    // path if close() reports an error (deferred write errors).
    void close();
    // Unnamed: links the file to the final path if that is free, else to a temporary name that
    // is then renamed over it; Named: renames. Closes the descriptor. Throws std::system_error
    // naming both paths on failure (the temporary file is then removed by the destructor).
    void commit();

  private:
    std::string final_path_;
    // Creates path_ exclusively under a fresh unpredictable name; for `link`, links the open
    // unnamed descriptor there instead of creating a file.
    void make_named(const std::string& extension, bool link);

    std::string path_;
    int fd_ = -1;
    bool unnamed_ = false;
    bool committed_ = false;
};

}  // namespace tessera::runtime
