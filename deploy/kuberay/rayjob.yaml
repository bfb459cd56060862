# SLAMuZero training as a KubeRay RayJob: an ephemeral cluster (same groups, resources and
# autoscaling bounds as raycluster.yaml) runs configs/paper.yaml and is deleted when the job ends.
#   kubectl create secret generic slamuzero-ray-auth --from-literal=token="$(openssl rand -hex 32)"
#   kubectl apply -f deploy/kuberay/rayjob.yaml && kubectl logs -f job/slamuzero-paper
# The entrypoint runs on the head, where RAY_ADDRESS points at the cluster (hence --address auto);
# rollout workers are placed on the rollout group by the `rollout` resource, the learner on the GPU
# group by its num_gpus. Keep the run dir on a persistent volume for --resume (not shown).
# Generated from raycluster.yaml's spec; tests/deploy checks the two stay the same.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: slamuzero-paper
  labels:
    app.kubernetes.io/name: slamuzero
spec:
  entrypoint: slamuzero train --address auto --config configs/paper.yaml --run-dir /home/ray/runs/paper actors.resources.rollout=1
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 3600
  activeDeadlineSeconds: 604800
  backoffLimit: 0
  submitterPodTemplate:
    spec:
      restartPolicy: Never
      containers:
      - name: submitter
        image: slamuzero:cpu
        resources:
          limits:
            cpu: 500m
            memory: 512Mi
          requests:
            cpu: 500m
            memory: 512Mi
        env:
        - name: RAY_AUTH_MODE
          value: token
        - name: RAY_AUTH_TOKEN
          valueFrom:
            secretKeyRef:
              name: slamuzero-ray-auth
              key: token
  rayClusterSpec:
    rayVersion: 2.60.0
    enableInTreeAutoscaling: true
    autoscalerOptions:
      upscalingMode: Default
      idleTimeoutSeconds: 300
      resources:
        limits:
          cpu: 500m
          memory: 512Mi
        requests:
          cpu: 500m
          memory: 512Mi
      env:
      - name: RAY_AUTH_MODE
        value: token
      - name: RAY_AUTH_TOKEN
        valueFrom:
          secretKeyRef:
            name: slamuzero-ray-auth
            key: token
    headGroupSpec:
      serviceType: ClusterIP
      rayStartParams:
        num-cpus: '0'
        dashboard-host: 0.0.0.0
        metrics-export-port: '8080'
      template:
        spec:
          containers:
          - name: ray-head
            image: slamuzero:cpu
            resources:
              limits:
                cpu: '2'
                memory: 8Gi
              requests:
                cpu: '2'
                memory: 8Gi
            ports:
            - containerPort: 6379
              name: gcs-server
            - containerPort: 8265
              name: dashboard
            - containerPort: 10001
              name: client
            - containerPort: 8080
              name: metrics
            env:
            - name: RAY_AUTH_MODE
              value: token
            - name: RAY_AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: slamuzero-ray-auth
                  key: token
            - name: SLAMUZERO_REDIS_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: slamuzero-redis
                  key: password
                  optional: true
            volumeMounts:
            - name: shm
              mountPath: /dev/shm
          volumes:
          - name: shm
            emptyDir:
              medium: Memory
              sizeLimit: 4Gi
    workerGroupSpecs:
    - groupName: rollout
      replicas: 2
      minReplicas: 1
      maxReplicas: 16
      rayStartParams:
        resources: '"{\"rollout\": 4}"'
        metrics-export-port: '8080'
      template:
        spec:
          containers:
          - name: ray-worker
            image: slamuzero:cpu
            resources:
              limits:
                cpu: '4'
                memory: 8Gi
              requests:
                cpu: '4'
                memory: 8Gi
            env:
            - name: RAY_AUTH_MODE
              value: token
            - name: RAY_AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: slamuzero-ray-auth
                  key: token
            - name: SLAMUZERO_REDIS_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: slamuzero-redis
                  key: password
                  optional: true
            volumeMounts:
            - name: shm
              mountPath: /dev/shm
          volumes:
          - name: shm
            emptyDir:
              medium: Memory
              sizeLimit: 2Gi
    - groupName: learner
      replicas: 1
      minReplicas: 0
      maxReplicas: 1
      rayStartParams:
        resources: '"{\"learner\": 1}"'
        metrics-export-port: '8080'
      template:
        spec:
          containers:
          - name: ray-worker
            image: slamuzero:cuda
            resources:
              limits:
                cpu: '8'
                memory: 32Gi
                nvidia.com/gpu: 1
              requests:
                cpu: '8'
                memory: 32Gi
                nvidia.com/gpu: 1
            env:
            - name: RAY_AUTH_MODE
              value: token
            - name: RAY_AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: slamuzero-ray-auth
                  key: token
            - name: SLAMUZERO_REDIS_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: slamuzero-redis
                  key: password
                  optional: true
            volumeMounts:
            - name: shm
              mountPath: /dev/shm
          volumes:
          - name: shm
            emptyDir:
              medium: Memory
              sizeLimit: 8Gi
