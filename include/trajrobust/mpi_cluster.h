// The MPI job (library trajrobust_mpi, built when CMake finds MPI and
// TRAJROBUST_WITH_MPI is on). The program calls these first and last.
#pragma once

namespace trajrobust {

// When mpirun or srun started this process (their environment variables),
// initialises MPI and installs its Cluster; otherwise does nothing, so a
// program started alone stays a single process. True if it did.
bool start_mpi_if_launched(int* argc, char*** argv);
// MPI_Finalize, and a single process again.
void finish_mpi();

}  // namespace trajrobust
