FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY common ./common
COPY services ./services
COPY scenarios ./scenarios
RUN pip install --no-cache-dir -e .
ENV PYTHONUNBUFFERED=1
