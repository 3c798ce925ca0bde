# Anthropic Messages API. Key: export ANTHROPIC_API_KEY=...
provider: anthropic
base_url: https://api.anthropic.com/v1
model: claude-sonnet-4-5
api_key_env: ANTHROPIC_API_KEY
effort: low            # extended thinking, budget_tokens 1024 / 4096 / 16000
image_size: 512        # longest side of each camera frame sent (pixels); null keeps it
jpeg_quality: 90
timeout_s: 120
max_retries: 4         # on 408/409/425/429/5xx and connection errors, with backoff
max_tokens: 1024       # floor for the answer budget (thinking budget comes on top)
temperature: null      # null: the provider's default
# Prices in USD per million tokens, for cost_usd in the logs. Fill them in
# from https://www.anthropic.com/pricing; null reports the cost as unknown.
price_input_per_mtok: null
price_output_per_mtok: null
