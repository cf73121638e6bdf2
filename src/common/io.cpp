#include "trajrobust/io.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "trajrobust/error.h"

namespace trajrobust {

void write_file_atomic(const std::string& path, const void* data, std::size_t size) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) fail(path, "cannot create temporary file");
    f.write(static_cast<const char*>(data), static_cast<std::streamsize>(size));
    f.flush();
    if (!f) {
      std::remove(tmp.c_str());
      fail(path, "write failed (disk full?)");
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    fail(path, "cannot rename temporary file: " + ec.message());
  }
}

void run_plot_script(const std::string& script, const std::string& run, const std::string& hint) {
  const char* py = std::getenv("TRAJROBUST_PYTHON");
  const std::string python = py != nullptr && *py != '\0' ? py : "/usr/bin/python3";
  const std::string cmd = "MPLBACKEND=Agg '" + python + "' '" + script + "' '" + run + "' 2>&1";
  if (std::system(cmd.c_str()) != 0) throw Error(run + ": the figures failed (" + cmd + "); " + hint);
}

}  // namespace trajrobust
