// Inputs for the cluster engines users scale out on: a Slurm job-array script and a Kubernetes
// Deployment manifest, each starting `criticvla worker --connect ENDPOINT` processes that join a
// coordinator started with `criticvla campaign run SPEC --db FILE --bind tcp://*:PORT`.
// We only generate the text; nothing here talks to Slurm or Kubernetes.
//
// Contract: the output is complete (sbatch FILE / kubectl apply -f FILE), deterministic for the
// same inputs, names derived from the campaign name are sanitised for each engine, and CURVE key
// paths are passed through as given (they are paths on the cluster nodes / in the pod).
// Both start the same worker command, worker_args(): the Slurm script keeps it in the bash array
// `worker=(...)` and adds `--name slurm-JOB-TASK-N`; the manifest's command + args are the same
// words followed by `--name $(POD_NAME)`.
// The Slurm script (tested on a real one-node cluster, scripts/slurm_local.sh):
// - runs in `workdir` (--chdir), so relative paths in the campaign's settings (agent.model=...) name
//   the files they named where the coordinator planned the campaign; one log per array task in
//   `log_dir`; exports OPENBLAS_NUM_THREADS=1, OMP_NUM_THREADS=1, SUMO_HOME (when the node has
//   none) and CRITICVLA_MODEL (when given); --cpus-per-task=1.
// - time limit per task: `time_limit`, or when empty slurm_time_limit().
// - a worker that exits 0 (the coordinator said stop, or none for --idle-exit seconds) ends its
//   task and cancels the array's tasks still pending (they would only wait for a coordinator that
//   is gone; running ones heard the stop themselves); exit 2 or 3 (bad arguments, refused key) ends the task; any other exit (a crash, a
//   job past its time limit) starts a fresh worker. SIGTERM (scancel, the time limit) ends the
//   task without cancelling the others; the coordinator re-queues the job it held.
#pragma once
#include <string>
#include <vector>

#include "coordinator/spec.h"

namespace cvla {

struct LauncherOptions {
  std::string connect;        // tcp://HOST:PORT of the coordinator, as the workers see it
  int workers = 0;            // array size / replicas; 0: min(jobs, 32)
  std::string exe = "criticvla";  // `campaign slurm` passes its own absolute path by default
  double idle_exit_s = 900;   // a worker exits after this long without a coordinator
  // CURVE (remote workers): worker secret key and coordinator public key.
  std::string curve_secret, curve_server;  // Slurm: file paths on the nodes
  std::string curve_k8s_secret;            // Kubernetes: name of a Secret holding worker.secret + coordinator.pub
  // Slurm
  std::string partition, time_limit, mem = "2G";  // time_limit "": slurm_time_limit()
  int max_running = 0;                            // --array=0-N%max_running; 0: no limit
  std::string workdir;                            // absolute; "" : sbatch's (the submit folder)
  std::string log_dir;                            // per-task logs; "" : workdir (or the submit folder)
  std::string sumo_home = "/usr/share/sumo";      // SUMO_HOME where a node has none
  std::string model;                              // CRITICVLA_MODEL for the workers; "" : not set
  // Kubernetes
  std::string image = "criticvla:latest", k8s_namespace;
};

int planned_jobs(const CampaignSpec& spec);
// The array size / replicas: o.workers, or min(jobs, 32).
int launcher_workers(const CampaignSpec& spec, const LauncherOptions& o);
// The worker command both launchers start, without --name: exe, "worker", --connect, --idle-exit
// and the CURVE options (Slurm: the key files on the nodes; Kubernetes: the mounted Secret).
std::vector<std::string> worker_args(const LauncherOptions& o, bool k8s);
// Slurm time limit per array task when none is given: every task running its even share of the
// jobs, each up to job_timeout_s, plus 10 minutes (start, model load), in whole minutes, as
// [D-]HH:MM:SS.
std::string slurm_time_limit(const CampaignSpec& spec, int workers);
std::string slurm_script(const CampaignSpec& spec, const LauncherOptions& o);
std::string k8s_manifest(const CampaignSpec& spec, const LauncherOptions& o);

}  // namespace cvla
